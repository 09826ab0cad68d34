"""Trials: one controller, one command, one seed, run through the harness, as a flat record,
stored under a digest of everything that changes it (:class:`StoredTask`), so that a resumed
request runs only what is not stored yet. The comparison and the robustness grid run them
through :func:`evaluation.parallel.run_parallel`.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import sys
import traceback
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from sim.files import write_text_atomic
from sim.engine import DEFAULT_ENGINE, engine_class
from sim.harness import EpisodeConfig, VelocityCommand, run_episode
from sim.metrics import metrics_identity, metrics_of
from sim.physics import PhysicsVariation
from sim.pushes import PushSpec


class StoredTask:
    """A unit of work whose result is stored under :attr:`key`, a digest of :meth:`identity`."""

    def identity(self) -> dict:
        raise NotImplementedError

    @property
    def key(self) -> str:
        """Identity of the task: a digest of everything that changes its result."""
        return digest(self.identity())


@dataclass(frozen=True)
class TrialSpec(StoredTask):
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
    init_base_velocity_mps: float = 0.02
    """Uniform +- noise on the initial horizontal base velocity (``EpisodeConfig``): with the joint
    noise alone, 10 nominal runs of a walker ended on the same gait (a CI of 1e-5 m/s)."""
    init_hold_max_s: float = 0.05
    """Up to this long a nominal-pose hold before the controller starts (``EpisodeConfig``): its
    gait starts at another phase of the metric window in each run. Part of every trial's identity,
    so results stored before these two existed run again."""
    controller_kwargs: dict = field(default_factory=dict)
    fingerprint: str = ""
    """:func:`controller_fingerprint` of the controller: its files (checkpoints) and the model."""
    record_path: str | None = None
    """Where to save the per-step record (.npz); None keeps only the summary."""
    physics: dict = field(default_factory=dict)
    """Changed physics: the non-nominal fields of a :class:`sim.physics.PhysicsVariation`."""
    condition: dict = field(default_factory=dict)
    """The evaluation condition that made ``pushes`` from the seed (:meth:`VariedCondition.identity`);
    empty: nominal, ``pushes`` as given."""
    engine: str = DEFAULT_ENGINE
    """Physics engine of the trial (:data:`sim.engine.ENGINES`)."""

    def identity(self) -> dict:
        out = {k: v for k, v in asdict(self).items() if k != "record_path"}
        for name in ("physics", "condition"):  # nominal trials keep the identity they had before these existed
            if not out[name]:
                del out[name]
        return with_engine(out, self.engine)

    @property
    def settings_key(self) -> str:
        """Identity of the request's settings shared by all its trials (not controller, speed or run)."""
        own = ("controller", "speed_cmd_mps", "run", "seed", "controller_kwargs", "fingerprint")
        if self.condition:  # the pushes follow from the condition and the seed: they differ between runs
            own += ("pushes",)
        return digest({**{k: v for k, v in self.identity().items() if k not in own}, "seed_of_run0": self.seed - self.run})


CONDITIONS = ("varied", "nominal")
"""Evaluation conditions of repeated runs: ``varied`` (:class:`VariedCondition`), ``nominal``
(only the initial state differs between runs: joint angles, base velocity, the start's hold)."""


@dataclass(frozen=True)
class VariedCondition:
    """What differs between the repeated runs of a request besides the initial state: a
    random schedule of small horizontal pushes at the base, drawn from the run's seed alone,
    so every controller gets the same pushes (in its own heading frame) in run r. The first
    push comes ``first_push_s`` after the warm-up, the next ones ``interval_s`` apart; each
    lasts ``push_duration_s`` with a force in ``push_force_n`` in a uniform direction.

    The forces stay below the smallest 0.1 s push a committed walker survives at its worst
    gait phase (student 8 N, mpc 11 N; README): the runs differ, the walkers do not fall (4 runs
    of 12 s at 0.15 m/s: no fall of mpc, ppo, eco, student; at 5-15 N student fell in 4 of 4,
    mpc in 1)."""

    push_force_n: tuple[float, float] = (3.0, 8.0)
    push_duration_s: float = 0.1
    first_push_s: tuple[float, float] = (0.5, 1.5)
    interval_s: tuple[float, float] = (3.0, 5.0)

    def __post_init__(self):
        for lo, hi in (self.push_force_n, self.first_push_s, self.interval_s):
            if not 0 <= lo <= hi:
                raise ValueError(f"range ({lo}, {hi}) needs 0 <= low <= high")
        if not self.push_duration_s > 0 or not self.interval_s[0] > self.push_duration_s:
            raise ValueError("pushes need a positive duration shorter than the interval between them")

    def identity(self) -> dict:
        """What goes into a trial's identity: resumed results are never mixed across conditions."""
        return {"name": "varied", **asdict(self)}

    def pushes(self, seed: int, warmup_s: float, duration_s: float) -> tuple[PushSpec, ...]:
        """The schedule of run ``seed`` in an episode of ``duration_s``: same seed, same pushes."""
        rng = np.random.default_rng([int(seed), 0x9057])  # a stream of its own, not the harness's joint noise
        out, t = [], warmup_s + rng.uniform(*self.first_push_s)
        while t + self.push_duration_s <= duration_s:
            out.append(PushSpec(force_n=round(float(rng.uniform(*self.push_force_n)), 3),
                                direction_deg=round(float(rng.uniform(0.0, 360.0)), 2),
                                duration_s=self.push_duration_s, at_s=round(float(t), 4)))
            t += rng.uniform(*self.interval_s)
        return tuple(out)

    def describe(self) -> str:
        f, a, i = self.push_force_n, self.first_push_s, self.interval_s
        return (f"a seeded random schedule of horizontal pushes at the base, the same for every controller in "
                f"run r: {f[0]:g}-{f[1]:g} N for {self.push_duration_s:g} s in a uniform direction (of the robot's "
                f"heading), the first {a[0]:g}-{a[1]:g} s after the warm-up, then every {i[0]:g}-{i[1]:g} s")


def with_engine(fields: dict, engine: str) -> dict:
    """An identity's ``fields`` with the engine's :meth:`sim.engine.Engine.identity` in place of
    its name (for Drake its name, version and contact parameters, so a result is never reused
    across engines or contact settings), left out where that is None (MuJoCo: the identity
    results had before a second engine)."""
    ident = engine_class(engine).identity()
    return {**{k: v for k, v in fields.items() if k != "engine"}, **({} if ident is None else {"engine": ident})}


def digest(payload) -> str:
    """Short stable hash of a JSON-able payload (floats rounded to 9 digits)."""
    def norm(x):
        if isinstance(x, float):
            return round(x, 9)
        if isinstance(x, dict):
            return {str(k): norm(v) for k, v in sorted(x.items())}
        if isinstance(x, (list, tuple)):
            return [norm(v) for v in x]
        return x
    text = json.dumps(norm(payload), sort_keys=True, default=_json_default)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def model_digest(path: str | Path) -> str:
    """Digest of an MJCF file without its XML comments and with whitespace collapsed: editing the
    documentation in the model file does not invalidate stored results, any change to what
    MuJoCo compiles does."""
    text = " ".join(re.sub(r"<!--.*?-->", "", Path(path).read_text(), flags=re.S).split())
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def controller_fingerprint(name: str, controller=None, **kwargs) -> str:
    """What besides a trial's own settings changes a controller's results: its name and
    options, the files it loads (``controller.fingerprint()``, e.g. checkpoint hashes) and
    the robot model file."""
    from controllers.registry import resolve
    from sim.robot import MODEL_FILE

    controller = controller if controller is not None else resolve(name, **kwargs)
    own = controller.fingerprint() if hasattr(controller, "fingerprint") else None
    return digest({"name": name, "kwargs": kwargs, "files": own, "model": model_digest(MODEL_FILE)})


def episode_config(spec: TrialSpec) -> EpisodeConfig:
    physics = PhysicsVariation(**spec.physics)
    return EpisodeConfig(
        duration_s=spec.duration_s,
        timestep_s=physics.timestep_s or EpisodeConfig.timestep_s,
        physics=physics,
        command=VelocityCommand.constant(spec.speed_cmd_mps, spec.vy_cmd_mps, spec.yaw_rate_cmd_radps),
        pushes=spec.pushes,
        init_joint_noise_rad=spec.init_joint_noise_rad,
        init_base_velocity_mps=spec.init_base_velocity_mps,
        init_hold_max_s=spec.init_hold_max_s,
        seed=spec.seed,
        engine=spec.engine,
    )


def run_trial(spec: TrialSpec) -> dict:
    """Run one trial; any exception becomes a failed record carrying its message."""
    from controllers.registry import make

    base = dict(controller=spec.controller, speed_cmd_mps=spec.speed_cmd_mps, run=spec.run, seed=spec.seed,
                trial_key=spec.key, settings_key=spec.settings_key, fingerprint=spec.fingerprint,
                metrics_key=METRICS_KEY, engine=spec.engine)
    try:
        controller = make(spec.controller, **spec.controller_kwargs)
        with single_thread_numerics():
            result = run_episode(controller, episode_config(spec))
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
        "condition": spec.condition.get("name", "nominal"),
        "pushes": [asdict(p) for p in spec.pushes],
        "push_start_s": list(result.push_start_s),
        "physics": dict(spec.physics),
        "total_mass_kg": result.total_mass_kg,
        "diagnostics": result.diagnostics,
    }


@contextmanager
def single_thread_numerics():
    """One torch thread (when a controller has imported torch) and one BLAS thread while a trial
    runs, the caller's settings restored after. A policy's batch-1 forward pass gains nothing from
    threads, and with every core busy (parallel trials, trainings) its thread pool's waiting made a
    learned controller 10-20x slower (the actions are the same: identical trajectories). BLAS
    threads split the MPC's sums in an order that changes from run to run: the same mpc trial
    differed by up to 1.4e-8 in its metrics, at one thread by 5e-12."""
    from threadpoolctl import threadpool_limits

    torch = sys.modules.get("torch")
    before = torch.get_num_threads() if torch is not None else 1
    if before != 1:
        torch.set_num_threads(1)
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            yield
    finally:
        if before != 1:
            torch.set_num_threads(before)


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
    """Write JSON (NaN as null) atomically: a reader never sees half a file."""
    write_text_atomic(path, json.dumps(clean_floats(payload), indent=1, default=_json_default))


def load_records(folder: Path, key_field: str) -> dict[str, dict]:
    """key -> record of every readable JSON record in the folder (an unreadable one is
    reported and left out, so that its trial runs again)."""
    out = {}
    for path in sorted(Path(folder).glob("*.json")):
        try:
            record = json.loads(path.read_text())
            out[record[key_field]] = record
        except (OSError, json.JSONDecodeError, KeyError, TypeError):
            print(f"warning: {path} is unreadable; it will run again", file=sys.stderr)
    return out


METRICS_KEY = digest(metrics_identity())
"""Digest of the metric code's version and constants (:func:`sim.metrics.metrics_identity`),
stored with every trial: a stored trial with another one was measured by other metric code
and runs again (:func:`load_trials`) instead of being summarized with missing or stale metrics."""


def load_trials(folder: Path) -> dict[str, dict]:
    """trial key -> record of the stored trials measured with the current metric code
    (:data:`METRICS_KEY`); the others are reported and left out, so that they run again
    (their files are overwritten then)."""
    stored = load_records(folder, "trial_key")
    stale = [k for k, r in stored.items() if r.get("metrics_key") != METRICS_KEY]
    if stale:
        print(f"note: {len(stale)} stored trials in {folder} were measured with older metric code "
              f"(before sim.metrics.METRICS_VERSION {metrics_identity()['version']} or other actuator constants); "
              "they run again", file=sys.stderr)
    return {k: r for k, r in stored.items() if k not in stale}


def current_fingerprints(stored: dict[str, dict], requested: dict[str, str]) -> dict[str, str | None]:
    """Fingerprint of every controller that has stored trials, as its files are now."""
    current = dict(requested)
    for name in {r["controller"] for r in stored.values()} - set(current):
        try:
            current[name] = controller_fingerprint(name)
        except Exception:  # a controller that no longer exists: its trials stay out
            current[name] = None
    return current


def summary_records(stored: dict[str, dict], settings: str, fingerprints: dict) -> list[dict]:
    """The stored trials made with these settings, of controllers whose files are unchanged."""
    return [r for r in stored.values()
            if r.get("settings_key") == settings and r.get("fingerprint") == fingerprints.get(r["controller"])]
