"""Everything the code uses by default is installed with the project."""

import pytest
import qpsolvers

from controllers.mpc import bench
from controllers.wbc.qp import WbcConfig


def test_every_default_solver_is_available():
    defaults = {WbcConfig().solver} | set(bench.DEFAULT_SOLVERS.split(","))
    missing = defaults - set(qpsolvers.available_solvers)
    assert not missing, f"solvers used by default but not installed: {sorted(missing)} (declare them in pyproject.toml)"


def test_imports_run_one_way_sim_then_controllers_then_evaluation():
    """sim/ imports neither controllers/ nor evaluation/; controllers/ does not import evaluation/."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    wrong = []
    for layer, above in (("sim", ("controllers", "evaluation")), ("controllers", ("evaluation",))):
        for path in (root / layer).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                         else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
                wrong += [f"{path.relative_to(root)} imports {n}" for n in names if n.split(".")[0] in above]
    assert not wrong, wrong


def test_the_deployed_policy_imports_nothing_from_training():
    """policy.py, spec.py, store.py and networks.py run a checkpoint without the training code."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "controllers" / "eco_policy"
    wrong = []
    for name in ("policy.py", "spec.py", "store.py", "networks.py"):
        for node in ast.walk(ast.parse((root / name).read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            wrong += [f"{name} imports {n}" for n in names if n.startswith("controllers.eco_policy.training")]
    assert not wrong, wrong


def test_evaluation_modules_call_each_other_as_library_functions():
    """No module of evaluation/ runs another through its command line (``other.main(argv)``) or
    reads another's summary file back: they call run_comparison, run_push_sweep, run_robustness."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "evaluation"
    modules = {p.stem for p in root.glob("*.py")}
    own_files = {"compare": "summary.json", "robustness": "summary.json", "push": "push.json"}
    wrong = []
    for path in root.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and node.attr == "main" and getattr(node.value, "id", None) in modules:
                wrong.append(f"{path.name} calls {node.value.id}.main")
            if isinstance(node, ast.Constant) and node.value in own_files.values() and own_files.get(path.stem) != node.value:
                wrong.append(f"{path.name} names {node.value}")
    assert not wrong, wrong


def test_every_console_script_runs_as_its_python_m_command():
    """Each [project.scripts] entry is a function that takes no argument (argv: sys.argv[1:])."""
    import importlib
    import inspect
    from pathlib import Path

    tomllib = pytest.importorskip("tomllib")
    scripts = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]["scripts"]
    assert {"bruce-compare", "bruce-push", "bruce-robustness", "bruce-train", "bruce-view", "bruce-headline"} <= set(scripts)
    for name, target in scripts.items():
        module, attr = target.split(":")
        inspect.signature(getattr(importlib.import_module(module), attr)).bind()  # callable with no argument
