"""The engine protocol and its registry (sim/engine.py): the one place that chooses an engine."""

import ast
from pathlib import Path

import pytest

from sim.engine import DEFAULT_ENGINE, ENGINES, Engine, engine_class, make_engine

ROOT = Path(__file__).resolve().parents[1]


def test_every_engine_has_what_the_protocol_names():
    wanted = {n for n in dir(Engine) if not n.startswith("_")} | set(Engine.__annotations__)
    for name, cls in ENGINES.items():
        assert cls.name == name
        missing = {n for n in wanted if not hasattr(cls, n)} - {"model", "data", "index", "terrain"}
        assert not missing, f"{name} lacks {sorted(missing)}"
    mujoco = make_engine(DEFAULT_ENGINE)
    assert {"model", "data", "index", "terrain"} <= set(vars(mujoco))


def test_an_unknown_engine_is_one_line_listing_the_names():
    with pytest.raises(ValueError, match="unknown engine 'bullet'; choose from mujoco, drake$"):
        engine_class("bullet")


def test_mujoco_trials_keep_their_stored_keys():
    """The keys of TrialSpec and PushTask computed before the engine protocol (results already
    stored under them are found again)."""
    from evaluation.push import PushTask
    from evaluation.trials import TrialSpec

    spec = TrialSpec("mpc", 0.1, 0, 0, 5.0)
    assert (spec.key, spec.settings_key) == ("4e1aa81a88dd04e1", "c3c4e90ae1827437")
    assert PushTask("mpc", 0.1, "liftoff_left", 0.1).key == "fa3536b43def72c8"


def test_no_string_test_of_an_engine_name_outside_the_registry():
    """``engine == "drake"`` and the like: an engine's abilities are its attributes instead."""
    wrong = []
    for layer in ("sim", "evaluation", "controllers"):
        for path in (ROOT / layer).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Compare):
                    names = [c.value for c in (node.left, *node.comparators) if isinstance(c, ast.Constant)]
                    if set(names) & set(ENGINES):
                        wrong.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not wrong, wrong
