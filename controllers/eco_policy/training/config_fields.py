"""Command-line flags generated from the training config dataclasses.

Every leaf field of :class:`~controllers.eco_policy.train.TrainConfig` (nested configs
included) becomes a flag ``--SECTION.FIELD`` (``--algo.num-epochs 4``,
``--env.randomization.floor-friction 0.5,1.5``) whose help text is the field's docstring and
whose default is the dataclass default, so that the command line cannot disagree with the
configs. Values: numbers, ``true`` / ``false``, comma-separated numbers for tuples, ``none``
for an optional term that is switched off.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import math
import textwrap
from functools import lru_cache

PREFIX = "cfg:"
"""Namespace prefix of the generated flags' argparse destinations."""


@lru_cache(maxsize=None)
def field_docs(cls) -> dict[str, str]:
    """Attribute docstrings (the string right after a field) and trailing ``# comments`` of a dataclass."""
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    lines = source.splitlines()
    body = ast.parse(source).body[0].body
    docs = {}
    for node, nxt in zip(body, body[1:] + [None]):
        if not isinstance(node, ast.AnnAssign) or not isinstance(node.target, ast.Name):
            continue
        name = node.target.id
        if isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str):
            docs[name] = " ".join(nxt.value.value.split())
        elif "#" in lines[node.lineno - 1]:
            docs[name] = lines[node.lineno - 1].split("#", 1)[1].strip()
    return docs


def leaf_fields(instance, prefix: str = ""):
    """(dotted name, default value, docstring) of every non-dataclass field, depth first."""
    docs = field_docs(type(instance))
    for f in dataclasses.fields(instance):
        value = getattr(instance, f.name)
        name = prefix + f.name
        if dataclasses.is_dataclass(value):
            yield from leaf_fields(value, name + ".")
        else:
            yield name, value, docs.get(f.name, "")


def parse_value(text: str, default):
    """A flag's text as the type of the field's default (tuples: comma-separated numbers)."""
    t = text.strip()
    if t.lower() == "none":
        return None
    if isinstance(default, bool):
        if t.lower() not in ("true", "false", "1", "0"):
            raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")
        return t.lower() in ("true", "1")
    if isinstance(default, int):
        return int(t)
    if isinstance(default, float):
        value = float(t)
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
        return value
    if isinstance(default, str):
        return t
    if isinstance(default, tuple) or default is None:
        if not t:
            return ()
        parts = tuple(float(x) for x in t.split(","))
        return tuple(int(p) if p.is_integer() and all(isinstance(d, int) for d in (default or ())) else p
                     for p in parts)
    raise argparse.ArgumentTypeError(f"this field ({type(default).__name__}) cannot be set from the command line")


def _typed(default):
    def convert(text: str):
        try:
            return parse_value(text, default)
        except ValueError:
            raise argparse.ArgumentTypeError(f"cannot read {text!r} as {type(default).__name__}")
    convert.__name__ = type(default).__name__ if default is not None else "value"
    return convert


def _shown(value) -> str:
    if isinstance(value, tuple):
        return ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value) or "()"
    return "none" if value is None else str(value)


TRAINING_FLAGS_HELP = ("every field of the training configuration (the defaults are the recipe's; the flags above "
                       "set several of them at once and are applied first; randomization, perturbations and noise "
                       "apply with --robust)")


def add_config_flags(parser: argparse.ArgumentParser, config, skip: tuple = (), title: str = "configuration fields",
                     description: str = TRAINING_FLAGS_HELP) -> None:
    """One flag per leaf field of ``config`` (a dataclass instance), in one argument group per
    nested config (``--algo.*``, ``--env.randomization.*``, ...)."""
    groups: dict[str, argparse._ArgumentGroup] = {}
    for name, default, doc in leaf_fields(config):
        if name in skip or isinstance(default, dict) or (isinstance(default, tuple) and default
                                                        and not all(isinstance(v, (int, float)) for v in default)):
            continue
        section = name.rpartition(".")[0]
        if section not in groups:
            heading = f"{title}: --{section.replace('_', '-')}.*" if section else title
            groups[section] = parser.add_argument_group(heading, None if groups else description)
        text = f"{doc} (default: {_shown(default)})" if doc else f"(default: {_shown(default)})"
        groups[section].add_argument("--" + name.replace("_", "-"), dest=PREFIX + name, type=_typed(default),
                                     default=argparse.SUPPRESS, help=text.replace("%", "%%"),
                                     metavar=type(default).__name__.upper() if default is not None else "VALUE")


def given_fields(args: argparse.Namespace) -> dict[str, object]:
    """Dotted field name -> value of the generated flags given on the command line."""
    return {k[len(PREFIX):]: v for k, v in vars(args).items() if k.startswith(PREFIX)}


def replace_fields(config, values: dict[str, object]):
    """``config`` with the dotted fields replaced (nested frozen dataclasses rebuilt)."""
    nested: dict[str, dict] = {}
    own = {}
    for name, value in values.items():
        head, _, rest = name.partition(".")
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            own[name] = value
    for head, sub in nested.items():
        own[head] = replace_fields(getattr(config, head), sub)
    return dataclasses.replace(config, **own)
