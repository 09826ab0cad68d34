"""What the evaluation commands share: their defaults, one-line usage errors, the checks of
their inputs, and command-line flags made from a settings dataclass.

A settings field becomes a flag when its metadata is an :func:`option`: ``--NAME`` (or the
option's ``flag``), its help the option's, its default the field's, its text turned into the
field's value by the option's ``parse``. A command's ``main(argv)`` parses its flags into the
settings (:func:`settings_from`) and hands them to the library function that runs them.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import MISSING, Field, fields
from datetime import datetime
from pathlib import Path
from typing import Callable

DEFAULT_CONTROLLERS = ("mpc", "ppo", "eco")
"""The committed controllers every comparison starts from."""
DEFAULT_SPEEDS_MPS = (0.1, 0.15, 0.2)
"""Commanded forward speeds of a comparison [m/s]."""
MAX_PUSH_FORCE_N = 300.0
"""Upper end of a push sweep's bisection [N]."""


class UsageError(ValueError):
    """Bad input to a command or to its settings: printed as one line, exit code 2."""


def option(help: str, *, flag: str | None = None, parse: Callable | None = None, default_text: str | None = None,
           **argparse_kwargs) -> dict:
    """The metadata of a settings field that is a flag: ``help`` (may name ``{placeholders}``
    filled by :func:`add_options`), ``flag`` (default ``--field-name``), ``parse`` (the flag's
    text -> the field's value), ``default_text`` (the default as the help shows it) and any
    other ``argparse`` keyword (``choices``, ``metavar``, ``action="append"``)."""
    return {"help": help, "flag": flag, "parse": parse, "default_text": default_text, "argparse": argparse_kwargs}


def _flag(f: Field) -> str:
    return f.metadata["flag"] or "--" + f.name.replace("_", "-")


def _default(f: Field):
    return f.default_factory() if f.default_factory is not MISSING else f.default


def text_of(value) -> str:
    """A value as a flag's text: tuples comma-separated, floats as ``:g``."""
    if isinstance(value, (tuple, list)):
        return ",".join(text_of(v) for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def add_options(parser: argparse.ArgumentParser, settings_type, **placeholders) -> None:
    """One flag per :func:`option` field of the dataclass ``settings_type``."""
    for f in fields(settings_type):
        if "help" not in f.metadata:
            continue
        meta, extra = f.metadata, {"metavar": _flag(f).lstrip("-").replace("-", "_").upper(), **f.metadata["argparse"]}
        help_text = meta["help"].format(**placeholders)
        if f.default is MISSING and f.default_factory is MISSING:
            parser.add_argument(_flag(f), dest=f.name, required=True, help=help_text, **extra)
            continue
        default = _default(f)
        if isinstance(default, bool):
            parser.add_argument(_flag(f), dest=f.name, action="store_true", help=help_text)
        elif "choices" in extra:
            parser.add_argument(_flag(f), dest=f.name, default=default, help=help_text,
                                **{k: v for k, v in extra.items() if k != "metavar"})
        elif extra.get("action") == "append":
            parser.add_argument(_flag(f), dest=f.name, default=[], help=help_text, **extra)
        elif meta["parse"] is not None:
            text = meta["default_text"] if meta["default_text"] is not None else None if default is None else text_of(default)
            parser.add_argument(_flag(f), dest=f.name, default=text, help=help_text, **extra)
        else:
            kind = str if default is None else type(default)
            parser.add_argument(_flag(f), dest=f.name, type=kind, default=default, help=help_text, **extra)


def settings_from(settings_type, args: argparse.Namespace):
    """The settings of parsed flags (:func:`add_options`); a bad value is a one-line UsageError
    that names its flag."""
    values = {}
    for f in fields(settings_type):
        if "help" not in f.metadata:
            continue
        value, parse = getattr(args, f.name), f.metadata["parse"]
        if parse is not None and value is not None:
            try:
                value = parse(value)
            except (ValueError, TypeError, argparse.ArgumentTypeError) as exc:
                text = str(exc)
                raise UsageError(text if text.startswith(_flag(f)) else f"{_flag(f)}: {text}") from None
        values[f.name] = value
    return settings_type(**values)


def describe(settings) -> str:
    """The fields of ``settings`` that differ from their defaults, as ``name=value`` (a report's
    line on what a library call ran)."""
    changed = [f"{f.name}={text_of(getattr(settings, f.name))}" for f in fields(settings)
               if f.default is MISSING and f.default_factory is MISSING or getattr(settings, f.name) != _default(f)]
    return ", ".join(changed) or "the defaults"


def parser_for(prog: str, doc: str, settings_type, epilog: str | None = None, **placeholders) -> argparse.ArgumentParser:
    """A command's parser: its description the first paragraph of ``doc``, its flags the settings'."""
    p = argparse.ArgumentParser(prog=prog, description=doc.split("\n\n")[0], epilog=epilog,
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_options(p, settings_type, **placeholders)
    return p


def run_command(body: Callable[[], int]) -> int:
    """``body()``, with a UsageError printed as one line ``error: ...`` and exit code 2."""
    try:
        return body()
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def names(text: str) -> tuple[str, ...]:
    """Comma-separated names."""
    return tuple(n.strip() for n in text.split(",") if n.strip())


def numbers(text: str) -> tuple[float, ...]:
    """Comma-separated finite numbers, at least one."""
    try:
        values = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ValueError(f"must be comma-separated numbers, got {text!r} (example: 0.1,0.15,0.2)") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise ValueError(f"needs at least one finite number, got {text!r}")
    return values


def check_labels(controllers) -> None:
    """Every controller of a request needs its own label (tables, figures and files are by label)."""
    from controllers import registry

    seen: dict[str, str] = {}
    for name in controllers:
        label = registry.split_label(name)[0]
        if label in seen:
            same = "is given twice" if seen[label] == name else f"names both {seen[label]!r} and {name!r}"
            raise UsageError(f"--controllers: label {label!r} {same}; give each controller its own label (LABEL=CHECKPOINT)")
        seen[label] = name


def controller_fingerprints(controllers) -> dict[str, str]:
    """Each controller's :func:`evaluation.trials.controller_fingerprint`; a name that does not
    resolve, or two controllers with one label, is a UsageError."""
    from controllers import registry
    from evaluation.trials import controller_fingerprint

    if not controllers:
        raise UsageError("--controllers is empty; give names such as --controllers stand,zero")
    check_labels(controllers)
    out = {}
    for name in controllers:
        try:
            out[name] = controller_fingerprint(name, registry.resolve(name))
        except registry.ControllerError as exc:
            raise UsageError(f"{exc} (fix --controllers)")
    return out


def check_engine(engine: str) -> None:
    """A UsageError, in one line, when the engine is unknown or a package it needs is not installed."""
    from sim.engine import engine_class

    try:
        engine_class(engine).check_installed()
    except (ValueError, ImportError) as exc:
        raise UsageError(f"--engine {engine}: {exc}") from None


def output_folder(out: Path | None, kind: str) -> Path:
    """``out``, or ``results/<kind>-<timestamp>`` when None; checked by :func:`check_out_dir`."""
    if out is None:
        out = Path("results") / f"{kind}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
        out.parent.mkdir(parents=True, exist_ok=True)
    check_out_dir(Path(out))
    return Path(out)


def check_out_dir(out: Path) -> None:
    """An --out folder that exists (or can be made in an existing folder) and is writable."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is a file, not a folder; give a folder")
    if not out.parent.is_dir():
        raise UsageError(f"--out {out}: parent folder {out.parent} does not exist; create it first (mkdir -p {out.parent})")
    if not os.access(out if out.exists() else out.parent, os.W_OK | os.X_OK):
        raise UsageError(f"--out {out}: no permission to write there; choose another folder")
    try:
        out.mkdir(exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write there ({exc.strerror or exc}); choose another folder")
