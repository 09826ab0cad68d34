"""Name -> controller, in one table.

A controller is named by one of: a built-in name (:data:`BUILTINS`, ``name -> "module:attr"``
of its factory, imported on first use so that start-up stays light); the name of a folder of
learned checkpoints under ``controllers/eco_policy/checkpoints/`` (found once, at import);
``package.module:Factory`` (a user's controller class, nothing to register); or
``LABEL=CHECKPOINT``: the learned controller in a checkpoint file, under any label (its kind,
``ppo`` / ``eco`` / ``student`` ..., is read from the file: :func:`checkpoint_kind`).
``register`` adds a factory at run time (tests, notebooks). Any of these followed by
``+speed`` (e.g. ``eco+speed``) runs inside the leg-odometry speed loop of
:mod:`controllers.speed_loop`.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Callable

from controllers.eco_policy.store import CHECKPOINT_DIR, learned_names  # CHECKPOINT_DIR: also the registry's name for it
from sim.controller import Controller

BUILTINS: dict[str, str] = {
    "stand": "controllers.basic:StandController",
    "zero": "controllers.basic:ZeroTorqueController",
    "mpc": "controllers.mpc.controller:MpcController",
    "centroidal_mpc": "controllers.mpc.centroidal:CentroidalMpcController",
    "mpc_oracle": "controllers.mpc.variants:mpc_oracle",
    "centroidal_mpc_oracle": "controllers.mpc.variants:centroidal_mpc_oracle",
    "mpc_pd": "controllers.eco_policy.training.imitation:PdTeacher",
    "wbc_balance": "controllers.wbc.balance:WbcBalanceController",
    "policy": "controllers.eco_policy.policy:PolicyController",
}
LEARNED_FACTORY = "controllers.eco_policy.policy:factory"
"""``factory(name)`` -> the factory of the learned controller ``name`` (imported on first use:
the registry imports the policy, never the other way round)."""
LEARNED = learned_names()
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


def split_label(name: str) -> tuple[str, str | None]:
    """``"LABEL=CHECKPOINT"`` -> (label, checkpoint path); any other name -> (name, None).
    The label is what tables and figures show."""
    if "=" not in name:
        return name, None
    label, path = name.split("=", 1)
    return label.strip(), path.strip()


def checkpoint_kind(path: str | Path) -> str:
    """The kind of learned controller a checkpoint file holds, read from the file: "student"
    for a policy distilled by imitation, otherwise its training algorithm ("ppo", "eco", ...).
    A missing or foreign file raises ``CheckpointError``."""
    from controllers.eco_policy.policy import load_checkpoint

    _, cfg = load_checkpoint(path)
    return "student" if cfg.get("imitation") else str(cfg["algo"]["algo"])


SPEED_LOOP_SUFFIX = "+speed"


def is_known(name: str) -> bool:
    """A registered name, "package.module:Factory" naming a user's controller class, or
    "LABEL=CHECKPOINT" (any non-empty label and path); any of them with the "+speed" suffix."""
    if name.endswith(SPEED_LOOP_SUFFIX) and len(name) > len(SPEED_LOOP_SUFFIX):
        return is_known(name[: -len(SPEED_LOOP_SUFFIX)])
    if "=" in name:
        return all(split_label(name))
    return name in available() or (":" in name and all(name.split(":", 1)))


def make(name: str, **kwargs) -> Controller:
    if name.endswith(SPEED_LOOP_SUFFIX) and len(name) > len(SPEED_LOOP_SUFFIX):
        from controllers.speed_loop import SpeedLoop

        return SpeedLoop(make(name[: -len(SPEED_LOOP_SUFFIX)], **kwargs))
    if "=" in name:  # e.g. "a=runs/eco/checkpoint.pt": the checkpoint's own kind, named by the label
        label, path = split_label(name)
        controller = _attr(LEARNED_FACTORY)(checkpoint_kind(path))(checkpoint=path, **kwargs)
        controller.name = label
        return controller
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
        if "=" in name:
            raise ControllerError(f"{name!r} needs a label and a checkpoint path: LABEL=PATH/checkpoint.pt")
        raise ControllerError(f"unknown controller {name!r}; available: {', '.join(available())} "
                              "(or package.module:Factory, or LABEL=CHECKPOINT)")
    label, path = split_label(name.removesuffix(SPEED_LOOP_SUFFIX))
    if path is not None and not Path(path).is_file():
        what = "is a folder; give the checkpoint.pt file" if Path(path).is_dir() else "does not exist"
        raise ControllerError(f"checkpoint {path} of {label!r} {what}")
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
