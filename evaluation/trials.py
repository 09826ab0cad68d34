"""Trials: one controller, one command, one seed, run through the harness, as a flat record.

Both the comparison and the push sweeps run their trials through :func:`run_trials`,
in parallel worker processes, with a progress bar.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Iterable

from tqdm import tqdm

from sim.harness import EpisodeConfig, VelocityCommand, run_episode
from sim.metrics import metrics_of
from sim.pushes import PushSpec


@dataclass(frozen=True)
class TrialSpec:
    controller: str
    speed_cmd_mps: float
    run: int
    seed: int
    duration_s: float
    warmup_s: float = 2.0
    vy_cmd_mps: float = 0.0
    yaw_rate_cmd_radps: float = 0.0
    pushes: tuple[PushSpec, ...] = ()
    init_joint_noise_rad: float = 0.02
    controller_kwargs: dict = field(default_factory=dict)
    record_path: str | None = None
    """Where to save the per-step record (.npz); None keeps only the summary."""

    @property
    def key(self) -> tuple:
        return (self.controller, round(self.speed_cmd_mps, 6), self.run, self.seed)


def episode_config(spec: TrialSpec) -> EpisodeConfig:
    return EpisodeConfig(
        duration_s=spec.duration_s,
        command=VelocityCommand.constant(spec.speed_cmd_mps, spec.vy_cmd_mps, spec.yaw_rate_cmd_radps),
        pushes=spec.pushes,
        init_joint_noise_rad=spec.init_joint_noise_rad,
        seed=spec.seed,
    )


def run_trial(spec: TrialSpec) -> dict:
    """Run one trial; any exception becomes a failed record carrying its message."""
    from controllers.registry import make

    base = dict(controller=spec.controller, speed_cmd_mps=spec.speed_cmd_mps, run=spec.run, seed=spec.seed)
    try:
        result = run_episode(make(spec.controller, **spec.controller_kwargs), episode_config(spec))
        if spec.record_path:
            result.save(spec.record_path)
        metrics = metrics_of(result, spec.warmup_s)
    except Exception as exc:
        return {**base, "fell": False, "failed": True, "error": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc(limit=4)}
    return {
        **base,
        "fell": result.fell,
        "fall_reason": result.fall_reason,
        "fall_time_s": result.fall_time_s,
        "failed": result.failed,
        "error": result.error,
        **metrics,
        "push_start_s": list(result.push_start_s),
        "diagnostics": result.diagnostics,
    }


def run_trials(
    specs: Iterable[TrialSpec], *, jobs: int = 1, desc: str = "trials",
    on_result: Callable[[TrialSpec, dict], None] | None = None,
) -> list[dict]:
    """Run trials (in ``jobs`` processes when > 1), calling ``on_result`` as each finishes."""
    specs = list(specs)
    results: list[dict | None] = [None] * len(specs)
    bar = tqdm(total=len(specs), desc=desc, unit="trial", disable=not specs)
    if jobs <= 1 or len(specs) <= 1:
        for i, spec in enumerate(specs):
            results[i] = run_trial(spec)
            if on_result:
                on_result(spec, results[i])
            bar.update()
    else:
        with ProcessPoolExecutor(max_workers=jobs, mp_context=worker_context()) as pool:
            futures = {pool.submit(run_trial, spec): i for i, spec in enumerate(specs)}
            for fut in as_completed(futures):
                i = futures[fut]
                results[i] = fut.result()
                if on_result:
                    on_result(specs[i], results[i])
                bar.update()
    bar.close()
    return results


def worker_context():
    """Fresh worker interpreters: forking a parent that has already run torch's thread
    pool can deadlock the workers."""
    import multiprocessing

    return multiprocessing.get_context("spawn")


def default_jobs() -> int:
    return max(1, min(len(os.sched_getaffinity(0)), 8))


def _json_default(obj):
    if hasattr(obj, "item"):
        return obj.item()
    if isinstance(obj, (set, tuple)):
        return list(obj)
    return str(obj)


def clean_floats(value):
    """NaN / inf -> None, recursively, so the JSON is standard."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: clean_floats(v) for k, v in value.items()}
    if isinstance(value, list):
        return [clean_floats(v) for v in value]
    return value


def write_json_atomic(path: Path, payload) -> None:
    """Write JSON through a temporary file and rename: a reader never sees half a file."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump(clean_floats(payload), fh, indent=1, default=_json_default)
    os.replace(tmp, path)


def write_text_atomic(path: Path, text: str) -> None:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)


def spec_dict(spec: TrialSpec) -> dict:
    return asdict(spec)
