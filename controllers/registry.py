"""Name -> controller factory. Built-ins register here; later packages and users extend it."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from sim.controller import Controller

_FACTORIES: dict[str, Callable[..., Controller]] = {}
_LAZY: dict[str, str] = {}
"""Names whose factory lives in a module imported on first use (keeps start-up light)."""


class UnknownControllerError(KeyError):
    def __str__(self) -> str:
        return str(self.args[0])


def register(name: str, factory: Callable[..., Controller], *, overwrite: bool = False) -> None:
    """Make ``make(name)`` call ``factory(**kwargs)``."""
    if name in _FACTORIES and not overwrite:
        raise ValueError(f"controller {name!r} is already registered")
    _FACTORIES[name] = factory


def register_lazy(name: str, module: str) -> None:
    """``module`` registers ``name`` when imported."""
    _LAZY[name] = module


def available() -> list[str]:
    return sorted(set(_FACTORIES) | set(_LAZY))


def is_known(name: str) -> bool:
    """A registered name, "package.module:Factory" naming a user's controller class, or
    "NAME=CHECKPOINT" (a learned controller on another checkpoint file)."""
    if "=" in name:
        base, path = name.split("=", 1)
        return bool(path) and is_known(base)
    return name in _FACTORIES or name in _LAZY or (":" in name and all(name.split(":", 1)))


def make(name: str, **kwargs) -> Controller:
    if "=" in name:  # e.g. "ppo=runs/ppo/checkpoint.pt"
        base, path = name.split("=", 1)
        return make(base, checkpoint=path, **kwargs)
    if ":" in name and name not in _FACTORIES:
        import importlib

        module, attr = name.split(":", 1)
        try:
            return getattr(importlib.import_module(module), attr)(**kwargs)
        except (ImportError, AttributeError) as exc:
            raise UnknownControllerError(f"cannot load controller {name!r}: {exc}") from None
    if name not in _FACTORIES and name in _LAZY:
        import importlib

        importlib.import_module(_LAZY[name])
    if name not in _FACTORIES:
        raise UnknownControllerError(f"unknown controller {name!r}; available: {', '.join(available())}")
    return _FACTORIES[name](**kwargs)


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


def _register_builtins() -> None:
    from controllers import basic

    register("stand", basic.StandController)
    register("zero", basic.ZeroTorqueController)
    register_lazy("mpc", "controllers.mpc")
    register_lazy("wbc_balance", "controllers.wbc")
    for name in ("ppo", "eco", "policy"):
        register_lazy(name, "controllers.eco_policy.policy")
    checkpoints = Path(__file__).resolve().parent / "eco_policy" / "checkpoints"
    if checkpoints.is_dir():
        for folder in checkpoints.iterdir():
            if folder.is_dir() and any(folder.glob("**/checkpoint.pt")):
                register_lazy(folder.name, "controllers.eco_policy.policy")


_register_builtins()
