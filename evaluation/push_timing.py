"""When in the gait cycle a push is survived: one push per start time over a gait cycle.

    python -m evaluation.push_timing --controllers ppo,eco --direction 0 --forces 8,10,15,20

The push sweep (:mod:`evaluation.push`) finds the largest push at the two lift-off moments. This
asks the question the other way round: for each controller and force, a push of --duration s in
--direction deg starts at each of --starts times evenly spread over one --cycle s after the
warm-up: the seeded walk to each start is simulated once, and every force is tried from a snapshot
there (simulator and controller state, as in the sweep). A gait that survives at some
starts and falls at others is caught by timing; one that falls at every start by the push's
size. Survival as in the sweep: no fall within 3 s after the push ends. Prints one row per
controller and force ('.' survived, 'F' fell) and writes timing.csv and timing.md atomically.
"""

from __future__ import annotations

import csv
import io
import math
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

from controllers.eco_policy.spec import GAIT_CYCLE_S
from controllers.registry import split_label
from evaluation.cli import (
    DEFAULT_CONTROLLERS, MAX_PUSH_FORCE_N, UsageError, controller_fingerprints, names, numbers, option, output_folder,
    parser_for, run_command, settings_from,
)
from evaluation.parallel import default_jobs, run_parallel
from evaluation.push import SURVIVAL_S
from sim.files import write_text_atomic


@dataclass(frozen=True)
class TimingSettings:
    """One timing scan; each field is a flag of ``python -m evaluation.push_timing``, its help the field's."""

    controllers: tuple[str, ...] = field(default=DEFAULT_CONTROLLERS, metadata=option(
        "comma-separated controller names (as in evaluation.compare), or NAME=CHECKPOINT", parse=names))
    forces_n: tuple[float, ...] = field(default=(5.0, 10.0, 15.0, 20.0), metadata=option(
        "push forces [N], comma-separated", flag="--forces", parse=numbers))
    direction_deg: float = field(default=0.0, metadata=option("push direction (0 = forward, counter-clockwise) [deg]",
                                                              flag="--direction"))
    duration_s: float = field(default=0.1, metadata=option("push duration [s]", flag="--duration"))
    speed_mps: float = field(default=0.1, metadata=option("walking speed command [m/s]", flag="--speed"))
    warmup_s: float = field(default=2.0, metadata=option("walk this long before the first start time [s]",
                                                         flag="--warmup"))
    cycle_s: float = field(default=GAIT_CYCLE_S, metadata=option(
        "span of the start times [s] (default: the learned policies' gait cycle)", flag="--cycle"))
    starts: int = field(default=11, metadata=option("start times, evenly spaced over --cycle (its end excluded)"))
    seed: int = field(default=0, metadata=option("seed of the walking episode before the push"))
    jobs: int = field(default_factory=default_jobs, metadata=option("worker processes"))
    out: Path | None = field(default=None, metadata=option("output folder (default: results/push_timing-<timestamp>)",
                                                           parse=Path))

    def __post_init__(self):
        if not all(0 < f <= MAX_PUSH_FORCE_N for f in self.forces_n):
            raise UsageError(f"--forces must lie in (0, {MAX_PUSH_FORCE_N:g}] N, got {self.forces_n}")
        if not (math.isfinite(self.duration_s) and 0 < self.duration_s <= 5.0):
            raise UsageError(f"--duration must be a push length in (0, 5] s, got {self.duration_s}")
        if not (math.isfinite(self.cycle_s) and self.cycle_s > 0) or self.starts < 1:
            raise UsageError(f"--cycle must be positive and --starts at least 1, got {self.cycle_s} and {self.starts}")
        if not math.isfinite(self.warmup_s) or self.warmup_s < 0:
            raise UsageError(f"--warmup must be a finite, non-negative number of seconds, got {self.warmup_s}")
        if not math.isfinite(self.speed_mps) or abs(self.speed_mps) > 1.0:
            raise UsageError(f"--speed must be a finite speed within +-1 m/s, got {self.speed_mps}")
        if not math.isfinite(self.direction_deg) or self.jobs < 1:
            raise UsageError("--direction must be finite and --jobs at least 1")

    @property
    def start_times_s(self) -> tuple[float, ...]:
        return tuple(self.warmup_s + k * self.cycle_s / self.starts for k in range(self.starts))


@dataclass(frozen=True)
class Trial:
    controller: str
    start_s: float
    settings: TimingSettings


def survives(trial: Trial) -> tuple[bool, ...]:
    """Walk once to ``trial.start_s`` and snapshot there; from the snapshot, one push per force: no fall
    for SURVIVAL_S after the push ends (per force, in ``settings.forces_n`` order)."""
    from controllers.registry import make
    from sim.harness import EpisodeConfig, VelocityCommand, run_episode
    from sim.pushes import PushSpec

    s = trial.settings

    def config(force_n: float) -> EpisodeConfig:
        push = PushSpec(force_n=force_n, direction_deg=s.direction_deg, duration_s=s.duration_s, at_s=trial.start_s)
        return EpisodeConfig(duration_s=trial.start_s + s.duration_s + SURVIVAL_S, pushes=(push,), seed=s.seed,
                             command=VelocityCommand.constant(s.speed_mps), init_joint_noise_rad=0.0)

    walk = run_episode(make(trial.controller), config(0.0), snapshot_on_push=True)
    if walk.failed or walk.snapshot is None:
        raise RuntimeError(f"{trial.controller}: could not walk to {trial.start_s:g} s ({walk.error or 'fell'})")
    results = [run_episode(None, config(f), start=walk.snapshot) for f in s.forces_n]
    for r in results:
        if r.failed:
            raise RuntimeError(f"{trial.controller}: {r.error}")
    return tuple(not r.fell for r in results)


def run_timing(settings: TimingSettings) -> tuple[Path, list[dict]]:
    """Every (controller, force, start) trial: the output folder and one row per trial (timing.csv, timing.md)."""
    controller_fingerprints(settings.controllers)
    out = output_folder(settings.out, "push_timing")
    trials = [Trial(c, t, settings) for c in settings.controllers for t in settings.start_times_s]
    survived = run_parallel(survives, trials, jobs=settings.jobs, desc="push timing", unit="start")
    by_start = {(t.controller, t.start_s): dict(zip(settings.forces_n, oks)) for t, oks in zip(trials, survived)}
    rows = [{"controller": split_label(c)[0], "force_n": f, "start_s": round(t, 4),
             "phase": round((t - settings.warmup_s) / settings.cycle_s, 4), "survived": by_start[c, t][f]}
            for c in settings.controllers for f in settings.forces_n for t in settings.start_times_s]
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(out / "timing.csv", text.getvalue())
    write_text_atomic(out / "timing.md", markdown(rows, settings))
    return out, rows


def pattern(rows: list[dict], controller: str, force_n: float) -> str:
    """'.' / 'F' per start time, in time order."""
    cells = sorted((r["start_s"], r["survived"]) for r in rows if r["controller"] == controller and r["force_n"] == force_n)
    return " ".join("." if ok else "F" for _, ok in cells)


def markdown(rows: list[dict], s: TimingSettings) -> str:
    labels = list(dict.fromkeys(r["controller"] for r in rows))
    lines = [f"# Push timing: {s.duration_s:g} s pushes at {s.direction_deg:g} deg, walking at {s.speed_mps:g} m/s",
             "", f"Settings: {asdict(s)}", "",
             f"Start times {s.warmup_s:g}-{s.warmup_s + s.cycle_s:g} s in {s.starts} steps ('.' survived, 'F' fell "
             f"within {SURVIVAL_S:g} s after the push).", "", "| controller | force [N] | over the cycle | survived |",
             "|---|---|---|---|"]
    for c in labels:
        for f in s.forces_n:
            cells = pattern(rows, c, f)
            lines.append(f"| {c} | {f:g} | `{cells}` | {cells.count('.')}/{s.starts} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    def body() -> int:
        p = parser_for("python -m evaluation.push_timing", __doc__, TimingSettings)
        settings = settings_from(TimingSettings, p.parse_args(argv))
        out, rows = run_timing(settings)
        width = max(len(split_label(c)[0]) for c in settings.controllers)
        for c in dict.fromkeys(r["controller"] for r in rows):
            for f in settings.forces_n:
                print(f"{c:<{width}}  {f:6g} N  {pattern(rows, c, f)}")
        print(f"results written to {out}/ (timing.csv, timing.md); '.' survived, 'F' fell")
        return 0

    return run_command(body)


if __name__ == "__main__":
    sys.exit(main())
