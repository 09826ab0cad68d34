"""Where the committed learned controllers live: one folder per name under ``checkpoints/``.

Read by the registry (which names exist) and by the policy (which files a name loads); it
imports neither, so that they do not import each other.
"""

from __future__ import annotations

from pathlib import Path

CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"
"""One folder per learned controller name (its checkpoints in versioned sub-folders)."""
REPO_ROOT = CHECKPOINT_DIR.parents[2]
"""The repository: records hold paths relative to it, so that they mean the same on every clone."""


def repo_relative(path) -> str:
    """``path`` relative to the repository when it lies inside (else as given, resolved)."""
    resolved = Path(path).resolve()
    try:
        return str(resolved.relative_to(REPO_ROOT))
    except ValueError:
        return str(resolved)


def from_repo(path) -> Path:
    """A recorded path: relative ones are relative to the repository."""
    path = Path(path)
    return path if path.is_absolute() else REPO_ROOT / path


def checkpoints_for(name: str) -> list[Path]:
    """Every checkpoint.pt below ``checkpoints/<name>/``, in sorted order (newest tag last)."""
    return sorted((CHECKPOINT_DIR / name).glob("**/checkpoint.pt"))


PROBES_DIR = "probes"
"""The folder of probe runs and seeds not chosen: their checkpoints are not controllers (run one
with ``LABEL=PATH``)."""


def learned_names() -> frozenset[str]:
    """``ppo`` and ``eco`` (a clear error later if their checkpoint is missing) and every
    folder that holds a checkpoint, but for ``PROBES_DIR``."""
    found = {p.name for p in CHECKPOINT_DIR.iterdir()
             if p.is_dir() and p.name != PROBES_DIR and any(p.glob("**/checkpoint.pt"))} \
        if CHECKPOINT_DIR.is_dir() else set()
    return frozenset({"ppo", "eco"} | found)
