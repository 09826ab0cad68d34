"""Copy a finished (or stopped) training run into the committed checkpoints folder.

    python -m controllers.eco_policy.package runs/eco_v0.10 --name eco --tag v0.10 --command "..."

Writes controllers/eco_policy/checkpoints/<name>/<tag>/: checkpoint.pt (the policy only),
config.json, progress.csv, curves.png and a README.md with the command, seed, environment
steps, wall-clock time and the last iteration's numbers. The resume state is not copied.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import torch

from controllers.eco_policy.policy import CHECKPOINT_DIR, load_checkpoint
from evaluation.curves import plot_runs, read_progress


def package(run: Path, name: str, tag: str, command: str, notes: str = "") -> Path:
    run = Path(run)
    load_checkpoint(run / "checkpoint.pt")  # refuse to package a broken checkpoint
    dest = CHECKPOINT_DIR / name / tag
    dest.mkdir(parents=True, exist_ok=True)
    for f in ("checkpoint.pt", "config.json", "progress.csv"):
        shutil.copy2(run / f, dest / f)
    cfg = json.loads((run / "config.json").read_text())
    limit_w = cfg["algo"]["energy_limit_w"] if cfg["algo"]["algo"] != "ppo" else None
    plot_runs([dest], dest / "curves.png", {"energy_cost_w": limit_w, "mirror_cost": 0.05} if limit_w else None)
    blob = torch.load(run / "checkpoint.pt", map_location="cpu", weights_only=False)
    progress = read_progress(dest)
    last = {k: v[-1] for k, v in progress.items()}
    lines = [
        f"# {name} / {tag}", "",
        f"- algorithm: `{cfg['algo']['algo']}`; seed {cfg['seed']}; command vx {cfg['env']['command_vx_mps']} m/s",
        f"- command: `{command}`",
        f"- iterations {blob['iteration']}, environment steps {blob['env_steps']:,}, "
        f"training wall-clock {blob['wall_s'] / 3600:.2f} h on this machine (2 CPU cores)",
        f"- stepping reference weight at this checkpoint: {blob.get('reference_scale', 0.0):g} "
        f"(fade {cfg['reference_fade'][0]} -> {cfg['reference_fade'][1]} iterations; the controller adds it "
        "when the weight is above zero)",
        f"- last iteration: episode length {last.get('episode_length_s', float('nan')):.2f} s, "
        f"energy cost {last.get('energy_cost_w', float('nan')):.2f} W, mirror cost {last.get('mirror_cost', float('nan')):.3f}, "
        f"lambda energy {last.get('lambda_energy', float('nan')):.4f}, lambda mirror {last.get('lambda_mirror', float('nan')):.4f}",
        "", "Files: `checkpoint.pt` (policy), `config.json` (resolved configuration), `progress.csv` (one row per",
        "iteration, every logged quantity), `curves.png` (reward, episode length, energy, mirror cost, lambdas).", "",
    ]
    if notes:
        lines += ["## Notes", "", notes, ""]
    (dest / "README.md").write_text("\n".join(lines))
    return dest


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m controllers.eco_policy.package", description=__doc__.split("\n\n")[0])
    p.add_argument("run")
    p.add_argument("--name", required=True, help="controller name, e.g. eco or ppo")
    p.add_argument("--tag", required=True, help="sub-folder, e.g. v0.10")
    p.add_argument("--command", default="", help="the training command, for the README")
    p.add_argument("--notes", default="", help="free text appended to the README")
    args = p.parse_args(argv)
    if not (Path(args.run) / "checkpoint.pt").exists():
        print(f"error: {args.run}/checkpoint.pt not found", file=sys.stderr)
        return 2
    print(package(Path(args.run), args.name, args.tag, args.command, args.notes))
    return 0


if __name__ == "__main__":
    sys.exit(main())
