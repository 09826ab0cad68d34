"""Copy a finished (or stopped) training run into the committed checkpoints folder.

    python -m controllers.eco_policy.package runs/eco_v0.10 --name eco --tag v0.10 --command "..."

Writes controllers/eco_policy/checkpoints/<name>/<tag>/: checkpoint.pt (the policy only),
config.json, progress.csv, phases.json (if any), curves.png and a README.md (the model card:
command, seed, the training-wheels milestones and phases with their environment steps and
hours, the last iteration's numbers). With ``--with-resume`` resume.pt is copied too, so
that a later session can continue the run exactly.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
from pathlib import Path

from controllers.eco_policy.training.algorithms import AlgoConfig
from controllers.eco_policy.training.config import GATE_WINDOW
from controllers.eco_policy.training.curves import plot_runs, read_progress

import torch

from controllers.eco_policy.policy import load_checkpoint
from controllers.eco_policy.store import CHECKPOINT_DIR, from_repo, repo_relative


def milestones(progress: dict[str, list[float]], episode_length_s: float) -> list[tuple[str, int]]:
    """(what, row index) of the training-wheels milestones reached in a progress log."""
    rows = range(len(progress.get("iteration", [])))
    robust = progress.get("robust_scale", [0.0] * len(rows))  # absent in runs without the ramp
    found = []
    tests = (
        ("assist fully faded (w = 1)", lambda i: progress["assist_scale"][i] == 0),
        ("reference at half weight (w = 0.5)", lambda i: progress["reference_scale"][i] <= 0.5),
        ("reference fully faded (w = 0)", lambda i: progress["reference_scale"][i] == 0),
        ("walking milestone: w = 0 and full-length episodes",
         lambda i: progress["reference_scale"][i] == 0 and progress["assist_scale"][i] == 0
         and progress["episode_length_s"][i] >= 0.95 * episode_length_s),
        ("robustness ramp started (r > 0)", lambda i: robust[i] > 0),
        ("randomization, noise and pushes at full scale (r = 1)", lambda i: robust[i] >= 1),
    )
    if "assist_scale" not in progress:
        return found
    for what, test in tests:
        hit = next((i for i in rows if test(i)), None)
        if hit is not None:
            found.append((what, hit))
    return found


def phase_entry_text(entry: dict) -> str:
    """One phases.json entry in words: a pipeline phase with what its gate measured before it, or
    the settings changed at a ``--resume``."""
    if "phase" not in entry:
        return "phase from here: " + ", ".join(f"{k} = {v}" for k, v in entry.items()
                                               if k not in ("iteration", "env_steps", "wall_s"))
    text = f"phase **{entry['phase']}** ({entry.get('reason', '')})"
    before = entry.get("measured_before")
    if before:
        text += (f": the last {GATE_WINDOW} iterations before it at {before['speed_ratio']:.2f} x the command, "
                 f"{before['energy_cost_w']:.2f} W, a fall every {before['time_between_falls_s']:.0f} s per robot")
    return text


def model_card_phases(progress: dict, cfg: dict, phases: list[dict]) -> list[str]:
    lines = ["## Training wheels and phases", "",
             "| milestone | iteration | env steps | hours |", "|---|---|---|---|"]
    wheels = cfg.get("curriculum", {}).get("enabled", False) and not cfg.get("init_from")
    for what, i in milestones(progress, cfg["env"]["episode_length_s"]) if wheels else ():
        lines.append(f"| {what} | {progress['iteration'][i]:.0f} | {progress['env_steps'][i]:,.0f} | "
                     f"{progress['wall_s'][i] / 3600:.2f} |")
    for ph in phases:
        lines.append(f"| {phase_entry_text(ph)} | {ph['iteration']} | {ph['env_steps']:,} | {ph['wall_s'] / 3600:.2f} |")
    return lines + [""] if len(lines) > 4 else []


def constraint_lines(progress: dict, cfg: dict, last_n: int = 10) -> list[str]:
    """The model card's energy terms: PPO's penalty, or the threshold, the multipliers over training
    and whether the constraint bound (lambda_energy > 0) and held at the end (the last ``last_n``
    iterations' training energy within 10 % of the threshold)."""
    episode_s, algo = cfg["env"]["episode_length_s"], cfg["algo"]
    if algo["algo"] == "ppo":
        coef = -dict(map(tuple, cfg["env"]["reward_scales_override"])).get("energy", 0.0)
        return [f"- energy: a reward penalty, mu_e = {coef:g} per W; mirror loss at the fixed weight "
                f"{algo.get('mirror_weight', AlgoConfig.mirror_weight):g}",
                "- no constraint and no multipliers (lambda 0 by construction): the `energy_limit_w` in config.json "
                "is the unused default of the constrained methods"]
    n = len(progress.get("iteration", []))
    if not n:
        return []
    limit_w = progress["energy_limit_w"][-1]
    schedule = cfg.get("energy_limit_schedule") or ()
    lam = progress["lambda_energy"]
    energy_w = sum(progress["energy_cost_w"][-last_n:]) / len(progress["energy_cost_w"][-last_n:])
    bound = next((int(progress["iteration"][i]) for i in range(n) if lam[i] > 0), None)
    held = energy_w <= 1.1 * limit_w
    lines = [
        f"- energy threshold at the last iteration: **{limit_w * episode_s:.0f} J per {episode_s:g} s = "
        f"{limit_w:.2f} W**" + (f" (scheduled: {schedule[0] * episode_s:.0f} J at iteration {schedule[2]} -> "
                                 f"{schedule[1] * episode_s:.0f} J at {schedule[3]})" if schedule else ""),
        f"- lambda_energy: " + (f"> 0 from iteration {bound}, at most {max(lam):.3f}, {lam[-1]:.3f} at the end"
                                if bound is not None else "0 throughout: **the constraint never bound**")
        + (" (cost advantages standardized: 1 = equal weight with the reward)"
           if algo.get("standardize_cost_advantages") else " (cost advantages in W)"),
        f"- lambda_mirror: at most {max(progress['lambda_mirror']):.3f}, {progress['lambda_mirror'][-1]:.3f} at the "
        f"end (mirror threshold {algo.get('mirror_limit', AlgoConfig.mirror_limit):g})",
        f"- training energy over the last {min(last_n, n)} iterations {energy_w:.2f} W against {limit_w:.2f} W: "
        + (f"**not satisfied** ({energy_w / limit_w - 1:+.0%})" if not held else
           f"**at the threshold** ({energy_w / limit_w - 1:+.0%}: within 10 %)" if energy_w >= 0.9 * limit_w else
           f"satisfied but **slack** ({energy_w / limit_w - 1:+.0%}: the threshold did not shape this policy)"
           if bound is None else
           f"**below the threshold** ({energy_w / limit_w - 1:+.0%}) after the constraint bound: lambda_energy "
           f"pushed the policy past it"),
    ]
    return lines


def disturbance_lines(cfg: dict, blob: dict, progress: dict) -> list[str]:
    """The model card's robustness terms of the last phase: randomization scale, training pushes
    and velocity impulses (with their impulse), sloped floors, and the multiplier rule."""
    env = cfg["env"]
    randomized = env["randomization"]["payload_kg"] is not None
    pert = env["perturbations"]
    pert_scale = progress.get("perturbation_scale", [math.nan])[-1]
    if not math.isfinite(pert_scale):  # runs before the push scale had its own column: it followed r
        pert_scale = blob.get("robust_scale", 0.0) if pert["push_interval_s"] or pert["impulse_interval_s"] else 0.0
    lines = [f"- domain randomization and observation noise: "
             + (f"on in the last phase, at scale r = {blob.get('robust_scale', 0.0):g} of the paper's ranges at this checkpoint"
                if randomized else "off")]
    if pert["push_interval_s"]:
        force = pert_scale * pert["push_force_n"]
        lines.append(f"- training pushes: every {pert['push_interval_s']:g} s, force uniform in +-{force:.3g} N per horizontal "
                     f"axis for {pert['push_duration_s']:g} s (impulse up to {force * pert['push_duration_s']:.3g} N s per "
                     f"axis; {pert_scale:.0%} of the configured {pert['push_force_n']:g} N at this checkpoint)")
    if pert["impulse_interval_s"]:
        lines.append(f"- velocity impulses: every {pert['impulse_interval_s']:g} s, up to "
                     f"{pert_scale * pert['impulse_lin_mps']:.3g} m/s per horizontal axis and "
                     f"{pert_scale * pert['impulse_ang_radps']:.3g} rad/s per axis")
    if not (pert["push_interval_s"] or pert["impulse_interval_s"]):
        lines.append("- training pushes and velocity impulses: off")
    slopes = [(name, env["randomization"].get(key)) for name, key in (("pitch", "slope_deg"), ("roll", "side_slope_deg"))]
    if any(bounds for _, bounds in slopes):
        r = blob.get("robust_scale", 1.0)
        lines.append("- terrain: each episode's floor plane sloped, " + ", ".join(
            f"{name} uniform in [{r * b[0]:g}, {r * b[1]:g}] deg" for name, b in slopes if b)
            + f" at this checkpoint (r = {r:g} of the configured ranges)")
    if cfg["algo"]["algo"] == "eco":
        rule = cfg["algo"].get("multiplier_rule", "adam")
        lines.append(f"- multiplier rule: {rule}" + (f", gains (Kp, Ki, Kd) = {tuple(cfg['algo']['pid_gains'])} on the "
                                                     "relative violation" if rule == "pid" else
                                                     f", Adam learning rate {cfg['algo']['lambda_lr']:g}")
                     + (f", lambda at most {cfg['algo']['lambda_max']:g}" if math.isfinite(cfg['algo']['lambda_max']) else ""))
    return lines


def checkpoint_source(run: Path, snapshot: int | None) -> Path:
    """The run's last checkpoint, or its snapshot of iteration ``snapshot``."""
    return run / "checkpoint.pt" if snapshot is None else run / "snapshots" / f"it{snapshot:05d}.pt"


def package(run: Path, name: str, tag: str, command: str, notes: str = "", with_resume: bool = False,
            snapshot: int | None = None) -> Path:
    """``snapshot``: package snapshots/itNNNNN.pt of the run instead of its last checkpoint."""
    run = Path(run)
    source = checkpoint_source(run, snapshot)
    load_checkpoint(source)  # refuse to package a broken checkpoint
    dest = CHECKPOINT_DIR / name / tag
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copy2(source, dest / "checkpoint.pt")
    files = ["config.json", "progress.csv"] + (["phases.json"] if (run / "phases.json").exists() else [])
    for f in files + (["resume.pt"] if with_resume else []):
        shutil.copy2(run / f, dest / f)
    cfg = json.loads((run / "config.json").read_text())
    limit_w = cfg["algo"]["energy_limit_w"] if cfg["algo"]["algo"] != "ppo" else None
    plot_runs([dest], dest / "curves.png", {"energy_cost_w": limit_w, "mirror_cost": AlgoConfig.mirror_limit} if limit_w else None)
    blob = torch.load(source, map_location="cpu", weights_only=False)
    progress = read_progress(dest)
    last = {k: v[-1] for k, v in progress.items()}
    phases = json.loads((run / "phases.json").read_text()) if (run / "phases.json").exists() else []
    wheels = cfg.get("curriculum", {}).get("enabled", False)
    lines = [
        f"# {name} / {tag}", "",
        f"- algorithm: `{cfg['algo']['algo']}`; seed {cfg['seed']}; command vx {cfg['env']['command_vx_mps']} m/s",
        f"- command: `{command}`",
        (f"- snapshot of iteration {snapshot}; the logs and resume.pt run on to iteration {int(progress['iteration'][-1])}\n"
         if snapshot is not None else "") +
        f"- iterations {blob['iteration']}, environment steps {blob['env_steps']:,}, "
        f"training wall-clock {blob['wall_s'] / 3600:.2f} h of the trainer process on this 2-core machine (one core per "
        "training; the hours below include slow-downs from other work on the machine)",
        f"- training wheels at this checkpoint: assist {blob.get('assist_scale', 0.0):g}, stepping reference "
        f"{blob.get('reference_scale', 0.0):g} ("
        + ("performance-gated fade, see below" if wheels else f"fixed fade {cfg['reference_fade']}")
        + "); the `ppo` / `eco` controllers refuse a checkpoint with either above zero",
        *disturbance_lines(cfg, blob, progress),
        f"- last iteration: episode length {last.get('episode_length_s', float('nan')):.2f} s, "
        f"energy cost {last.get('energy_cost_w', float('nan')):.2f} W, mirror cost {last.get('mirror_cost', float('nan')):.3f}, "
        f"lambda energy {last.get('lambda_energy', float('nan')):.4f}, lambda mirror {last.get('lambda_mirror', float('nan')):.4f}",
        *constraint_lines(progress, cfg),
        *([f"- started from `{repo_relative(from_repo(cfg['init_from']))}` (actor and observation normalizer; critic new): critic warm-up "
           f"{cfg.get('critic_warmup_iterations', 0)} iterations with the actor frozen, action std "
           + ("the starting policy's own" if cfg.get("keep_start_std") else f"{cfg['algo']['init_std']:g}")
           + f", behaviour cloning weight {cfg.get('bc_weight', 0.0):g} faded to 0 by iteration "
           f"{cfg.get('bc_until_iteration', 0)}"] if cfg.get("init_from") else []),
        "", "Files: `checkpoint.pt` (policy), `config.json` (resolved configuration), `progress.csv` (one row per",
        "iteration, every logged quantity), `curves.png` (reward, episode length, energy, mirror cost, lambdas).", "",
    ]
    if wheels or phases:
        lines += model_card_phases(progress, cfg, phases)
    if notes:
        lines += ["## Notes", "", notes, ""]
    (dest / "README.md").write_text("\n".join(lines))
    return dest


def probe_card(folder: Path, notes: str = "") -> Path:
    """README.md for a committed log folder (config.json and progress.csv, no policy): what was
    trained, for how long, and the energy terms of :func:`constraint_lines`."""
    folder = Path(folder)
    cfg = json.loads((folder / "config.json").read_text())
    progress = read_progress(folder)
    tail = lambda key: sum(progress[key][-10:]) / len(progress[key][-10:])
    lines = [
        f"# probe: {folder.name if folder.name != 'seed0' else folder.parent.name} (logs only; policy not committed)", "",
        f"- algorithm `{cfg['algo']['algo']}`, seed {cfg['seed']}, commands vx {cfg['env']['command_vx_mps']} m/s, "
        f"started from `{repo_relative(from_repo(cfg['init_from'])) if cfg.get('init_from') else None}`",
        f"- {int(progress['iteration'][-1])} iterations, {progress['env_steps'][-1]:,.0f} environment steps, "
        f"{progress['wall_s'][-1] / 3600:.2f} h on one core",
        f"- last 10 iterations: speed / command {tail('speed_ratio'):.2f}, episode length {tail('episode_length_s'):.1f} s",
        *constraint_lines(progress, cfg),
        "- files: `config.json` (the last phase's configuration), `progress.csv`"
        + (", `phases.json`" if (folder / "phases.json").exists() else ""),
    ]
    if notes:
        lines += ["", notes]
    (folder / "README.md").write_text("\n".join(lines) + "\n")
    return folder / "README.md"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m controllers.eco_policy.package", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("run")
    p.add_argument("--name", required=True, help="controller name, e.g. eco or ppo")
    p.add_argument("--tag", required=True, help="sub-folder, e.g. v0.10")
    p.add_argument("--command", default="", help="the training command, for the README")
    p.add_argument("--notes", default="", help="free text appended to the README")
    p.add_argument("--with-resume", action="store_true", help="also copy resume.pt (exact resume in a later session)")
    p.add_argument("--snapshot", type=int, default=None,
                   help="package the run's snapshots/itNNNNN.pt of this iteration instead of its last checkpoint")
    args = p.parse_args(argv)
    source = checkpoint_source(Path(args.run), args.snapshot)
    if not source.exists():
        print(f"error: {source} not found", file=sys.stderr)
        return 2
    print(package(Path(args.run), args.name, args.tag, args.command, args.notes, args.with_resume, args.snapshot))
    return 0


if __name__ == "__main__":
    sys.exit(main())
