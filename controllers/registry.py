"""Name -> controller, in one table.

A controller is named by one of: a built-in name (:data:`BUILTINS`, ``name -> "module:attr"``
of its factory, imported on first use so that start-up stays light); the name of a folder of
learned checkpoints under ``controllers/eco_policy/checkpoints/`` (found once, at import);
``package.module:Factory`` (a user's controller class, nothing to register); or
``NAME=CHECKPOINT`` (a learned controller on another checkpoint file). ``register`` adds a
factory at run time (tests, notebooks).
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Callable

from sim.controller import Controller

BUILTINS: dict[str, str] = {
    "stand": "controllers.basic:StandController",
    "zero": "controllers.basic:ZeroTorqueController",
    "mpc": "controllers.mpc.controller:MpcController",
    "centroidal_mpc": "controllers.mpc.centroidal:CentroidalMpcController",
    "mpc_pd": "controllers.eco_policy.training.imitation:PdTeacher",
    "wbc_balance": "controllers.wbc.balance:WbcBalanceController",
    "policy": "controllers.eco_policy.policy:PolicyController",
}
CHECKPOINT_DIR = Path(__file__).resolve().parent / "eco_policy" / "checkpoints"
"""One folder per learned controller name (its checkpoints in versioned sub-folders)."""
LEARNED_FACTORY = "controllers.eco_policy.policy:factory"
"""``factory(name)`` -> the factory of the learned controller ``name``."""


def _learned_names() -> frozenset[str]:
    """``ppo`` and ``eco`` (a clear error if their checkpoint is missing) and every checkpoint folder."""
    found = {p.name for p in CHECKPOINT_DIR.iterdir() if p.is_dir() and any(p.glob("**/checkpoint.pt"))} \
        if CHECKPOINT_DIR.is_dir() else set()
    return frozenset({"ppo", "eco"} | found)


LEARNED = _learned_names()
_FACTORIES: dict[str, Callable[..., Controller]] = {}


def _attr(path: str):
    module, attr = path.split(":", 1)
    return getattr(importlib.import_module(module), attr)


class UnknownControllerError(KeyError):
    def __str__(self) -> str:
        return str(self.args[0])


def register(name: str, factory: Callable[..., Controller], *, overwrite: bool = False) -> None:
    """Make ``make(name)`` call ``factory(**kwargs)``."""
    if name in _FACTORIES and not overwrite:
        raise ValueError(f"controller {name!r} is already registered")
    _FACTORIES[name] = factory


def available() -> list[str]:
    return sorted(set(_FACTORIES) | set(BUILTINS) | LEARNED)


def is_known(name: str) -> bool:
    """A registered name, "package.module:Factory" naming a user's controller class, or
    "NAME=CHECKPOINT" (a learned controller on another checkpoint file)."""
    if "=" in name:
        base, path = name.split("=", 1)
        return bool(path) and is_known(base)
    return name in available() or (":" in name and all(name.split(":", 1)))


def make(name: str, **kwargs) -> Controller:
    if "=" in name:  # e.g. "ppo=runs/ppo/checkpoint.pt"
        base, path = name.split("=", 1)
        return make(base, checkpoint=path, **kwargs)
    if name in _FACTORIES:
        return _FACTORIES[name](**kwargs)
    if name in BUILTINS:
        return _attr(BUILTINS[name])(**kwargs)
    if name in LEARNED:
        return _attr(LEARNED_FACTORY)(name)(**kwargs)
    if ":" in name:
        try:
            factory = _attr(name)
        except (ImportError, AttributeError) as exc:
            raise UnknownControllerError(f"cannot load controller {name!r}: {exc}") from None
        return factory(**kwargs)
    raise UnknownControllerError(f"unknown controller {name!r}; available: {', '.join(available())}")


class ControllerError(ValueError):
    """A controller name that cannot be turned into a working controller (one-line message)."""


def resolve(name: str, **kwargs) -> Controller:
    """``make`` for user input: every failure (unknown name, a ``module:Factory`` that does
    not import, something that is not a controller, a missing or corrupt checkpoint) becomes
    one :class:`ControllerError` line. Shared by compare, push and view."""
    if not is_known(name):
        raise ControllerError(f"unknown controller {name!r}; available: {', '.join(available())} "
                              "(or package.module:Factory)")
    try:
        controller = make(name, **kwargs)
    except UnknownControllerError as exc:
        raise ControllerError(str(exc)) from None
    except Exception as exc:
        first_line = (str(exc).strip().splitlines() or [""])[0]
        raise ControllerError(f"controller {name!r} cannot be created: {type(exc).__name__}: {first_line}") from None
    missing = [a for a in ("reset", "act", "control_period_s", "command_mode") if not hasattr(controller, a)]
    if missing:
        raise ControllerError(f"{name!r} made a {type(controller).__name__}, not a controller "
                              f"(missing {', '.join(missing)}; see sim/controller.py)")
    return controller
