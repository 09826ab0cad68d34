"""Learned policies as harness controllers: load a checkpoint, keep the observation
history, output the mean action at 100 Hz as PD targets (paper gains, harness clamp).

Registered names: ``ppo`` and ``eco`` (and any other folder under ``checkpoints/``): each
loads every ``checkpoint.pt`` below ``checkpoints/<name>/`` and, at reset, picks the one
whose training command range contains (or is nearest to) the commanded speed; of equals,
the newest (the last tag in sorted order: ``eco/v0.40`` over ``eco/v0.30``).
``make("policy", checkpoint=PATH)`` runs any checkpoint.

A checkpoint saved while the training wheels (assist wrench or stepping reference) were
still on is refused unless ``allow_assisted=True``: the harness cannot apply the assist,
and such a policy is not a walker on its own. Allowed, the controller adds the reference
(and bounds the residual) exactly as in training, without the assist.
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import torch

from controllers.eco_policy import spec
from controllers.eco_policy.networks import ActorCritic
from controllers.eco_policy.store import CHECKPOINT_DIR, checkpoints_for
from sim.controller import Observation
from sim.robot import NOMINAL_LEG_Q
from sim.rotations import euler_xyz

FORMAT = "bruce-eco-policy-v1"


class CheckpointError(RuntimeError):
    pass


def load_checkpoint(path: str | Path) -> tuple[ActorCritic, dict]:
    """(policy in eval mode, resolved training config) from a checkpoint.pt; clear errors
    for a missing, unreadable or foreign file. ``config["reference_scale"]`` is the weight of
    the stepping reference the policy was trained with at that checkpoint (0 when faded out),
    ``config["assist_scale"]`` that of the assist wrench."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} not found (train one: python -m controllers.eco_policy.train ...)")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:
        raise CheckpointError(f"checkpoint {path} is unreadable or corrupt ({type(exc).__name__}: {exc})") from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a {FORMAT} checkpoint")
    cfg = blob["config"]
    env, algo = cfg["env"], cfg["algo"]
    policy = ActorCritic(env["obs_frames"] * spec.OBS_FRAME, env["critic_frames"] * spec.CRITIC_FRAME, spec.ACTIONS,
                         tuple(algo["actor_hidden"]), tuple(algo["critic_hidden"]), algo["init_std"],
                         estimator_hidden=tuple(algo["estimator_hidden"]) if algo.get("velocity_estimator") else None,
                         estimate_imu_bias=algo.get("estimate_imu_bias", False))
    expected = {"obs": policy.obs_norm.mean.shape[-1], "actions": spec.ACTIONS}
    found = {k: tuple(v.shape) for k, v in blob["policy"].items() if k in ("obs_norm.mean", "log_std")}
    if found.get("obs_norm.mean", (expected["obs"],))[-1] != expected["obs"] or \
            found.get("log_std", (expected["actions"],))[-1] != expected["actions"]:
        raise CheckpointError(f"checkpoint {path} does not fit this robot: it maps {found.get('obs_norm.mean')} "
                              f"observations to {found.get('log_std')} actions, the robot needs {expected['obs']} "
                              f"({env['obs_frames']} frames x {spec.OBS_FRAME}) -> {expected['actions']}")
    try:
        missing, unexpected = policy.load_state_dict(blob["policy"], strict=False)
    except RuntimeError as exc:  # shapes that do not match the config
        raise CheckpointError(f"checkpoint {path} does not match its config: {str(exc).splitlines()[-1].strip()}") from None
    if unexpected or any(k.startswith(("actor.", "obs_norm.", "estimator.")) for k in missing):
        raise CheckpointError(f"checkpoint {path} does not match its config (missing {missing}, unexpected {unexpected})")
    policy.eval()
    return policy, {**cfg, "reference_scale": float(blob.get("reference_scale", 0.0)),
                    "assist_scale": float(blob.get("assist_scale", 0.0))}


def gait_cycle_s(cfg: dict) -> float:
    """The gait clock period a checkpoint was trained with (checkpoints before it was a setting: 0.55 s)."""
    return float(cfg["env"].get("gait_cycle_s", spec.GAIT_CYCLE_S))


class ObservationHistory:
    """The deployed policy's stacked observation (frames x 40, oldest first) built from harness
    observations: the one builder of the policy controller and of the imitation data."""

    def __init__(self, frames: int, clip: float, cycle_s: float, t0_s: float):
        self.frames, self.clip, self.cycle_s, self.t0_s = frames, clip, cycle_s, t0_s
        self.stack: np.ndarray | None = None

    def phase(self, t_s: float) -> float:
        """Gait clock phase in cycles, from the time since reset."""
        return ((t_s - self.t0_s) / self.cycle_s) % 1.0

    def frame(self, obs: Observation, last_action: np.ndarray, phase: float | None = None) -> np.ndarray:
        phase = self.phase(obs.t_s) if phase is None else phase
        return spec.policy_frame(obs.command[None], np.array([phase]), (obs.q - NOMINAL_LEG_Q)[None],
                                 obs.qd[None], obs.base_gyro[None], np.asarray(last_action)[None],
                                 euler_xyz(obs.base_quat_wxyz)[None, :2])[0]

    def push(self, obs: Observation, last_action: np.ndarray, phase: float | None = None) -> np.ndarray:
        """Add this tick's frame (the first fills the history) and return the stacked (frames * 40,)
        float32. ``phase``: the gait clock's phase (default: from the time since reset)."""
        f = np.clip(self.frame(obs, last_action, phase), -self.clip, self.clip).astype(np.float32)
        if self.stack is None:
            self.stack = np.tile(f, (self.frames, 1))
        else:
            self.stack = np.roll(self.stack, -1, axis=0)
            self.stack[-1] = f
        return self.stack.reshape(-1).copy()


class PolicyController:
    """Runs one or more checkpoints of a method; see the module docstring."""

    command_mode = "position"
    kp = None  # the paper's gains, as in training
    kd = None
    control_period_s = 0.01

    def __init__(self, name: str = "policy", checkpoint: str | Path | None = None, checkpoints: list | None = None,
                 allow_assisted: bool = False):
        self.name = name
        paths = [Path(checkpoint)] if checkpoint is not None else list(checkpoints or [])
        if not paths:
            raise CheckpointError(f"no checkpoint given for controller {name!r}")
        self.candidates = [load_checkpoint(p) + (p,) for p in paths]
        for _, cfg, path in self.candidates:
            if not allow_assisted and (cfg["assist_scale"] > 0 or cfg["reference_scale"] > 0):
                raise CheckpointError(
                    f"checkpoint {path} was saved with training wheels still on (assist {cfg['assist_scale']:g}, "
                    f"reference {cfg['reference_scale']:g}); pass allow_assisted=True to run it anyway")
        self.policy, self.cfg, self.path = self.candidates[-1]

    def _select(self, vx: float) -> None:
        def distance(c):
            lo, hi = c[1]["env"]["command_vx_mps"]
            return 0.0 if lo - 1e-9 <= vx <= hi + 1e-9 else min(abs(vx - lo), abs(vx - hi))

        self.policy, self.cfg, self.path = min(reversed(self.candidates), key=distance)

    def reset(self, obs: Observation) -> None:
        self._select(float(obs.command[0]))
        env = self.cfg["env"]
        self.history = ObservationHistory(env["obs_frames"], env["obs_clip"], gait_cycle_s(self.cfg), obs.t_s)
        self.action = np.zeros(spec.ACTIONS)

    def act(self, obs: Observation) -> np.ndarray:
        stacked = self.history.push(obs, self.action)
        with torch.no_grad():
            action = self.policy.action_mean(torch.from_numpy(stacked[None]))[0].numpy().astype(float)
        env = self.cfg["env"]
        self.action = np.clip(action, -env["action_clip"], env["action_clip"])
        return spec.joint_targets(self.action[None], np.array([self.history.phase(obs.t_s)]), self.cfg["reference_scale"],
                                  tuple(env["stepping_amplitude"]), env.get("residual_margin_rad", math.inf))[0]

    def fingerprint(self) -> list[str]:
        """Hashes of the checkpoint files this controller may run (for trial identities)."""
        import hashlib

        return [hashlib.sha256(Path(p).read_bytes()).hexdigest()[:16] for _, _, p in self.candidates]

    def diagnostics(self) -> dict:
        return {"checkpoint": str(self.path), "reference_scale": self.cfg["reference_scale"],
                "assist_scale": self.cfg["assist_scale"]}


def factory(name: str):
    def make(checkpoint: str | None = None, allow_assisted: bool = False) -> PolicyController:
        paths = [Path(checkpoint)] if checkpoint else checkpoints_for(name)
        if not paths:
            how = ("python -m controllers.eco_policy.imitate --teacher mpc ..." if name == "student" else
                   f"python -m controllers.eco_policy.train --algo {name if name in ('ppo', 'eco') else 'eco'} ...")
            raise CheckpointError(f"no checkpoint for controller {name!r} under {CHECKPOINT_DIR / name}; make one with {how}")
        return PolicyController(name, checkpoints=paths, allow_assisted=allow_assisted)

    return make


class _DeployedPolicy(torch.nn.Module):
    """Stacked raw observation (B, frames*40) -> leg joint targets q_des (B, 10)."""

    def __init__(self, policy: ActorCritic, clip: float):
        super().__init__()
        self.policy = copy.deepcopy(policy)
        self.policy.critic, self.policy.critic_norm = None, None  # the exports carry what acting reads
        self.policy.cost_critics = torch.nn.ModuleList()
        self.clip = clip
        self.register_buffer("nominal", torch.as_tensor(NOMINAL_LEG_Q, dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        action = self.policy.action_mean(obs).clamp(-self.clip, self.clip)
        return self.nominal + spec.ACTION_SCALE * action


def export(checkpoint: str | Path, out_dir: str | Path) -> dict[str, Path]:
    """Write policy.ts (TorchScript), policy.onnx and policy_spec.json into out_dir."""
    from sim.robot import KD_LEG, KP_LEG, LEG_JOINTS, TORQUE_LIMIT_NM

    policy, cfg = load_checkpoint(checkpoint)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    module = _DeployedPolicy(policy, cfg["env"]["action_clip"]).eval()
    example = torch.zeros(1, cfg["env"]["obs_frames"] * spec.OBS_FRAME)
    paths = {"torchscript": out / "policy.ts", "onnx": out / "policy.onnx", "spec": out / "policy_spec.json"}
    torch.jit.trace(module, example).save(str(paths["torchscript"]))
    torch.onnx.export(module, (example,), str(paths["onnx"]), input_names=["obs"], output_names=["q_des"],
                      dynamic_axes={"obs": {0: "batch"}, "q_des": {0: "batch"}}, dynamo=False)
    paths["spec"].write_text(json.dumps({
        "input": {"name": "obs", "frames": cfg["env"]["obs_frames"], "frame_size": spec.OBS_FRAME,
                  "order": "oldest frame first", "layout": spec.__doc__.split("\n\n")[1].replace("\n", " "),
                  "scales": spec.OBS_SCALES, "gait_cycle_s": gait_cycle_s(cfg), "clip": cfg["env"]["obs_clip"]},
        "output": {"name": "q_des", "joints": list(LEG_JOINTS), "unit": "rad",
                   "formula": "q_nominal + 0.25 * clip(action)", "q_nominal": NOMINAL_LEG_Q.tolist()},
        "pd": {"kp": KP_LEG.tolist(), "kd": KD_LEG.tolist(), "torque_limit_nm": TORQUE_LIMIT_NM, "rate_hz": 1000},
        "policy_rate_hz": round(1.0 / cfg["env"]["policy_dt_s"]),
    }, indent=1))
    return paths


def main(argv=None) -> int:
    import argparse
    import sys

    p = argparse.ArgumentParser(prog="python -m controllers.eco_policy.policy",
                                description="Export a checkpoint to TorchScript and ONNX for deployment.")
    p.add_argument("--checkpoint", required=True, help="a checkpoint.pt written by the trainer")
    p.add_argument("--out", required=True, help="folder for policy.ts, policy.onnx and policy_spec.json")
    args = p.parse_args(argv)
    try:
        paths = export(args.checkpoint, args.out)
    except CheckpointError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for kind, path in paths.items():
        print(f"{kind}: {path}")
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
