"""Training studies of the paper, planned as training runs and plotted from their logs.

    python -m evaluation.studies plan algorithms --seeds 0,1,2 --iterations 1500 --logdir runs/studies [--run]
    python -m evaluation.studies plan energy-coef --coefs 0.001,0.01,0.03 ...
    python -m evaluation.studies plan threshold --thresholds 20,40,60,80,100 ...
    python -m evaluation.studies plan lambda-lr --lrs 1e-3,1e-2,1e-1 ...
    python -m evaluation.studies plot runs/studies --out figures/
    python -m evaluation.studies runs eco=RUN_DIR ppo=RUN_DIR --out eco_vs_ppo.png
    python -m evaluation.studies harness runs/studies/threshold --runs 3 --duration 20

``plan`` prints one training command per run (folder ``<logdir>/<study>/<label>/seed<k>``)
and with ``--run`` executes them (``--jobs`` at a time, or on Ray with ``--executor ray``: the
evaluation's one runner, :func:`evaluation.parallel.run_parallel`);
runs already finished are skipped. ``plot`` draws, for every study folder it finds, the
training curves as mean ± std over seeds per label (reward, episode length, energy and
mirror cost), and for the threshold study the final energy and episode length against
the threshold. Missing runs are skipped with a note.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np

from controllers.eco_policy.training.algorithms import AlgoConfig
from controllers.eco_policy.training.env import EnvConfig
from controllers.eco_policy.training.curves import read_progress
from evaluation.cli import DEFAULT_SPEEDS_MPS, numbers, run_command, text_of
from evaluation.parallel import EXECUTORS, run_parallel
from sim.files import write_text_atomic

MIRROR_LIMIT = AlgoConfig.mirror_limit
EPISODE_S = EnvConfig.episode_length_s
STUDIES = ("algorithms", "energy-coef", "threshold", "lambda-lr")
CURVES = (("reward_per_step", "reward per step"), ("episode_length_s", "episode length [s]"),
          ("energy_cost_w", "energy cost [W]"), ("mirror_cost", "mirror cost"), ("lambda_energy", "λ energy"))


def plan(study: str, args) -> list[tuple[Path, list[str]]]:
    """(run folder, train argv) for every run of the study."""
    base = ["--iterations", str(args.iterations), "--no-progress"]
    base += ["--speed", str(args.speed)] if args.speed is not None else []
    base += ["--speed-range", args.speed_range] if args.speed_range else []
    base += ["--num-envs", str(args.num_envs)] if args.num_envs is not None else []
    base += shlex.split(args.extra or "")
    variants: list[tuple[str, list[str]]]
    if study == "algorithms":
        variants = [(a, ["--algo", a]) for a in args.algos.split(",")]
    elif study == "energy-coef":
        variants = [(f"mu{c}", ["--algo", "ppo", "--energy-coef", c]) for c in args.coefs.split(",")]
    elif study == "threshold":
        if args.schedule_from:
            start_j, first, last = args.schedule_from.split(",")
            variants = [(f"b{t}J", ["--algo", "eco", "--energy-schedule", f"{start_j},{t},{first},{last}"])
                        for t in args.thresholds.split(",")]
        else:
            variants = [(f"b{t}J", ["--algo", "eco", "--energy-threshold", t]) for t in args.thresholds.split(",")]
    elif study == "lambda-lr":
        variants = [(f"lr{x}", ["--algo", "eco", "--lambda-lr", x]) for x in args.lrs.split(",")]
    else:
        raise ValueError(f"unknown study {study!r}; choose from {', '.join(STUDIES)}")
    runs = []
    for label, extra in variants:
        for seed in (int(s) for s in args.seeds.split(",")):
            out = Path(args.logdir) / study / label / f"seed{seed}"
            runs.append((out, [*extra, *base, "--seed", str(seed), "--out", str(out)]))
    return runs


def _train(argv: list[str]) -> int:
    return subprocess.call([sys.executable, "-m", "controllers.eco_policy.train", *argv])


def run_planned(runs, jobs: int, executor: str) -> None:
    """The planned training runs that have no checkpoint.pt yet, ``jobs`` at a time (or on Ray)."""
    todo = [(out, argv) for out, argv in runs if not (out / "checkpoint.pt").exists()]
    for out, _ in todo:
        out.parent.mkdir(parents=True, exist_ok=True)
    run_parallel(_train, [argv for _, argv in todo], jobs=jobs, executor=executor, desc="study", unit="run")


def read_run(run: Path) -> dict:
    """A run's progress; a PPO run's logged energy_limit_w (unused: PPO has a penalty) left out."""
    progress = read_progress(run)
    config = Path(run) / "config.json"
    if config.exists() and json.loads(config.read_text())["algo"]["algo"] == "ppo":
        progress.pop("energy_limit_w", None)
    return progress


def collect(study_dir: Path) -> dict[str, list[dict]]:
    """label -> list of progress dicts (one per seed that has logged anything)."""
    out = {}
    for label_dir in sorted(p for p in study_dir.iterdir() if p.is_dir()):
        runs = [read_run(s) for s in sorted(label_dir.iterdir()) if (s / "progress.csv").exists()]
        runs = [r for r in runs if r]
        if runs:
            out[label_dir.name] = runs
    return out


def mean_std(runs: list[dict], key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = min(len(r["iteration"]) for r in runs)
    x = np.array(runs[0]["iteration"][:n])
    ys = np.array([r[key][:n] for r in runs], dtype=float)
    with warnings.catch_warnings():  # iterations where no run logged a value (e.g. no episode ended) stay NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        return x, np.nanmean(ys, axis=0), np.nanstd(ys, axis=0)


def plot_curves(data: dict[str, list[dict]], title: str, path: Path) -> Path:
    """The paper's training curves (reward, episode length, energy, mirror cost) and ECO's energy
    multiplier as mean ± std
    over the runs of each label; each label's energy threshold (if logged) dashed in its colour."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(CURVES), figsize=(4.2 * len(CURVES), 3.6))
    for label, runs in data.items():
        colour = None
        for ax, (key, _) in zip(axes, CURVES):
            if key not in runs[0]:
                continue
            x, m, s = mean_std(runs, key)
            (line,) = ax.plot(x, m, label=f"{label} (n={len(runs)})", color=colour)
            colour = line.get_color()
            ax.fill_between(x, m - s, m + s, alpha=0.2, color=colour)
            if key == "energy_cost_w" and "energy_limit_w" in runs[0]:
                _, limit, _ = mean_std(runs, "energy_limit_w")
                ax.plot(x, limit, "--", lw=1.0, color=colour, label=f"{label} threshold")
            if key == "mirror_cost":
                ax.axhline(MIRROR_LIMIT, color="k", ls=":", lw=0.8)
    for ax, (_, name) in zip(axes, CURVES):
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[2].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_study(study_dir: Path, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = collect(study_dir)
    if not data:
        print(f"note: {study_dir} has no runs with progress.csv; skipped")
        return []
    paths = [plot_curves(data, f"study: {study_dir.name} (mean ± std over seeds)", out / f"study_{study_dir.name}.png")]

    if study_dir.name == "threshold":
        labels = sorted(data, key=lambda l: float(l.strip("bJ")))
        thr = [float(l.strip("bJ")) for l in labels]
        final = lambda key: [np.nanmean([r[key][-1] for r in data[l]]) for l in labels]
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.6))
        a1.plot(thr, np.array(final("energy_cost_w")) * EPISODE_S, "o-", label="measured")
        a1.plot(thr, thr, "k--", lw=0.8, label="threshold")
        a1.set_xlabel("energy threshold b1 [J per 24 s]")
        a1.set_ylabel("final energy per 24 s [J]")
        a1.legend(fontsize=8)
        a2.plot(thr, np.array(final("episode_length_s")) / EPISODE_S, "o-")
        a2.set_xlabel("energy threshold b1 [J per 24 s]")
        a2.set_ylabel("normalized episode length")
        for a in (a1, a2):
            a.grid(alpha=0.3)
        fig.tight_layout()
        paths.append(out / "study_threshold_search.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths


def label_value(study: str, label: str) -> float:
    """The swept value in a label: b60J -> 60 (J per episode), mu0.01 -> 0.01, lr1e-2 -> 0.01."""
    prefix = {"threshold": "b", "energy-coef": "mu", "lambda-lr": "lr"}.get(study)
    if prefix is None or not label.startswith(prefix):
        raise ValueError(f"{label!r} is not a label of the {study} study")
    return float(label[len(prefix):].rstrip("J"))


def harness_study(study_dir: Path, args) -> Path:
    """Every run of a study (its last checkpoint) through the comparison harness, next to what
    its training measured: a markdown table and a figure of harness power, speed / command and
    falls against the swept value. Resumable: the comparison keeps its finished trials."""
    from evaluation.compare import CompareSettings, run_comparison

    study = study_dir.name
    runs = {f"{label.name}" + (f".{seed.name}" if len(seeds) > 1 else ""): seed
            for label in sorted(p for p in study_dir.iterdir() if p.is_dir())
            for seeds in [sorted(s for s in label.iterdir() if (s / "checkpoint.pt").exists())] for seed in seeds}
    if not runs:
        raise ValueError(f"{study_dir} has no run with a checkpoint.pt")
    out = Path(args.out) if args.out else study_dir / "harness"
    out.mkdir(parents=True, exist_ok=True)
    controllers = [f"{name}={run / 'checkpoint.pt'}" for name, run in runs.items()] + list(args.include)
    groups = run_comparison(CompareSettings(
        controllers=tuple(controllers), speeds_mps=numbers(args.speeds), runs=args.runs, duration_s=args.duration,
        warmup_s=args.warmup, condition=args.condition, jobs=args.jobs, reference="none", out=out / "compare")).groups
    by = {(g["controller"], g["speed_cmd_mps"]): g for g in groups}
    speeds = sorted({g["speed_cmd_mps"] for g in groups})
    rows = []
    for name, run in runs.items():
        progress = read_progress(run)
        tail = lambda key: float(np.nanmean(progress[key][-10:])) if key in progress else math.nan
        rows.append(dict(name=name, value=label_value(study, name.split(".")[0]), iterations=int(progress["iteration"][-1]),
                         train_energy_w=tail("energy_cost_w"), train_limit_w=tail("energy_limit_w"),
                         lambda_energy=progress.get("lambda_energy", [math.nan])[-1],
                         train_speed_ratio=tail("speed_ratio"), train_episode_s=tail("episode_length_s"),
                         harness={v: by.get((name, v)) for v in speeds}))
    rows.sort(key=lambda r: r["value"])
    cell = lambda g, key, f: "-" if g is None or not math.isfinite(g[f"{key}_mean"]) else format(g[f"{key}_mean"], f)
    head = ["run", "iterations", "training energy W (J / 24 s)", "lambda_energy"] + [
        f"{v:.2f} m/s: falls, speed, power W" for v in speeds]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        limit = "" if study != "threshold" else f" of {r['train_limit_w']:.2f}"
        lines.append("| " + " | ".join([
            r["name"], str(r["iterations"]), f"{r['train_energy_w']:.2f}{limit} ({r['train_energy_w'] * EPISODE_S:.0f} J)",
            f"{r['lambda_energy']:.3f}"] + [
            "-" if (g := r["harness"][v]) is None else f"{g['falls']}/{g['runs']}, {cell(g, 'speed_mean_mps', '.3f')}, "
            f"{cell(g, 'power_mean_w', '.2f')}" for v in speeds]) + " |")
    table = "\n".join(lines) + "\n"
    write_text_atomic(out / "table.md", table)
    plot_harness(rows, speeds, study, out / f"harness_{study}.png")
    print(table)
    return out


def plot_harness(rows: list[dict], speeds: list[float], study: str, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = [r["value"] for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    get = lambda v, key: [np.nan if r["harness"][v] is None else r["harness"][v][key] for r in rows]
    for v in speeds:
        axes[0].plot(x, get(v, "power_mean_w_mean"), "o-", label=f"harness {v:.2f} m/s")
        axes[1].plot(x, np.array(get(v, "speed_mean_mps_mean")) / v, "o-", label=f"{v:.2f} m/s")
        axes[2].plot(x, get(v, "falls"), "o-", label=f"{v:.2f} m/s")
    axes[0].plot(x, [r["train_energy_w"] for r in rows], "ks--", label="training energy")
    if study == "threshold":
        axes[0].plot(x, np.array(x) / EPISODE_S, "k:", lw=0.8, label="threshold")
    axes[1].axhspan(0.85, 1.15, color="g", alpha=0.1, label="within 15 %")
    name = {"threshold": "energy threshold b1 [J per 24 s]", "energy-coef": "energy penalty mu_e"}.get(study, study)
    for ax, title in zip(axes, ("power [W]", "speed / command", "falls")):
        ax.set_xlabel(name)
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
        if study == "energy-coef":
            ax.set_xscale("log")
    axes[0].legend(fontsize=7)
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m evaluation.studies", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    pp = sub.add_parser("plan", help="print (and with --run launch) the training runs of a study")
    pp.add_argument("study", choices=STUDIES)
    pp.add_argument("--logdir", default="runs/studies")
    pp.add_argument("--seeds", default="0,1,2")
    pp.add_argument("--iterations", type=int, default=1500)
    pp.add_argument("--num-envs", type=int, default=None, help="default: the trainer's (1024; 102 with --init-from)")
    pp.add_argument("--speed", type=float, default=None, help="one commanded speed [m/s] (default: the trainer's range)")
    pp.add_argument("--speed-range", default=None, help="lo,hi [m/s] of the commanded speed")
    pp.add_argument("--schedule-from", default=None, metavar="START_J,FROM,TO",
                    help="threshold study: each threshold T reached by --energy-schedule START_J,T,FROM,TO")
    pp.add_argument("--algos", default="ppo,eco,p3o,ipo,crpo")
    pp.add_argument("--coefs", default="0.001,0.01,0.03")
    pp.add_argument("--thresholds", default="20,40,60,80,100")
    pp.add_argument("--lrs", default="1e-3,1e-2,1e-1")
    pp.add_argument("--extra", default="", help="more train arguments, quoted")
    pp.add_argument("--run", action="store_true")
    pp.add_argument("--jobs", type=int, default=1)
    pp.add_argument("--executor", choices=EXECUTORS, default="local")
    ph = sub.add_parser("harness", help="evaluate every run of one study folder in the harness: table and figure")
    ph.add_argument("study_dir", help="e.g. runs/studies/threshold (label folders with seed folders inside)")
    ph.add_argument("--speeds", default=text_of(DEFAULT_SPEEDS_MPS), help="commanded speeds [m/s]")
    ph.add_argument("--runs", type=int, default=3, help="runs per controller and speed")
    ph.add_argument("--duration", type=float, default=20.0, help="episode length [s]")
    ph.add_argument("--warmup", type=float, default=2.0, help="seconds excluded from the metrics")
    ph.add_argument("--condition", choices=("nominal", "varied"), default="nominal", help="see evaluation.compare")
    ph.add_argument("--include", nargs="*", default=[], help="more controllers to evaluate alongside (e.g. eco mpc)")
    ph.add_argument("--jobs", type=int, default=2, help="worker processes")
    ph.add_argument("--out", default=None, help="folder (default STUDY_DIR/harness)")
    pl = sub.add_parser("plot", help="draw the figures of every study found under LOGDIR")
    pl.add_argument("logdir")
    pl.add_argument("--out", default=None, help="folder for the PNGs (default: LOGDIR)")
    pr = sub.add_parser("runs", help="the training curves of named runs side by side (e.g. ECO against PPO)")
    pr.add_argument("runs", nargs="+", metavar="LABEL=RUN_DIR", help="a label and a folder with progress.csv")
    pr.add_argument("--out", required=True, help="PNG file")
    pr.add_argument("--title", default="training curves", help="figure title")
    args = p.parse_args(argv)

    if args.cmd == "plan":
        runs = plan(args.study, args)
        for out, train_argv in runs:
            print("python -m controllers.eco_policy.train " + " ".join(shlex.quote(a) for a in train_argv))
        return run_command(lambda: run_planned(runs, args.jobs, args.executor) or 0) if args.run else 0
    if args.cmd == "harness":
        study_dir = Path(args.study_dir)
        if not study_dir.is_dir() or study_dir.name not in STUDIES:
            print(f"error: {study_dir} is not a study folder ({', '.join(STUDIES)})", file=sys.stderr)
            return 2
        try:
            harness_study(study_dir, args)
        except (ValueError, RuntimeError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        return 0
    if args.cmd == "runs":
        data = {}
        for item in args.runs:
            label, sep, folder = item.partition("=")
            if not sep or not (Path(folder) / "progress.csv").exists():
                print(f"error: {item!r}: give LABEL=RUN_DIR with a progress.csv in RUN_DIR", file=sys.stderr)
                return 2
            data.setdefault(label, []).append(read_run(Path(folder)))
        print(plot_curves(data, args.title, Path(args.out)))
        return 0
    logdir = Path(args.logdir)
    if not logdir.is_dir():
        print(f"error: {logdir} is not a folder", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else logdir
    out.mkdir(parents=True, exist_ok=True)
    found = [d for d in sorted(logdir.iterdir()) if d.is_dir() and d.name in STUDIES]
    if not found:
        print(f"note: no study folders ({', '.join(STUDIES)}) under {logdir}")
    for d in found:
        for path in plot_study(d, out):
            print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
