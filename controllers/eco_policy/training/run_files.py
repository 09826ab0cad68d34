"""The files of a training run: progress.csv (one row per iteration), phases.json (settings
changed at --resume) and the atomically written checkpoint / resume files."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import torch


def save_atomic(obj, path: Path) -> None:
    """torch.save through a temporary file and a rename: a reader never sees half a file."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def write_text_atomic(path: Path, text: str) -> None:
    """Write text through a temporary file and a rename."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def append_progress(path: Path, record: dict, fields: list[str]) -> None:
    """Append one row; a row with new columns (e.g. a resumed run with another reward set)
    widens the file, keeping every row already written."""
    if path.exists():
        with open(path, newline="") as fh:
            header = next(csv.reader(fh), [])
        if set(fields) - set(header):
            with open(path, newline="") as fh:
                old = list(csv.DictReader(fh))
            header += [f for f in fields if f not in header]
            with open(path, "w", newline="") as fh:
                w = csv.DictWriter(fh, fieldnames=header)
                w.writeheader()
                w.writerows(old)
        fields = header
    with open(path, "a", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
        if fh.tell() == 0:
            w.writeheader()
        w.writerow(record)


def truncate_progress(path: Path, iteration: int) -> None:
    """Drop the rows written after ``iteration`` (a resume continues from its checkpoint)."""
    if path.exists():
        lines = path.read_text().splitlines(keepends=True)
        keep = [lines[0]] + [ln for ln in lines[1:] if int(ln.split(",", 1)[0]) <= iteration]
        path.write_text("".join(keep))


def append_phase(path: Path, record: dict) -> None:
    phases = json.loads(path.read_text()) if path.exists() else []
    phases.append(record)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(phases, indent=1))
    os.replace(tmp, path)
