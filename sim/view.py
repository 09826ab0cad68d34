"""Meshcat view of a harness episode: primitive shapes of the MuJoCo geoms, and the floor.

    python -m sim.view --controller stand --duration 10 [--speed 0.1] [--record out.html]

The episode runs through the same harness as every comparison, then plays back in the
browser at real-time pace; ``--record`` writes a self-contained HTML animation instead
of (or besides) the live view.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

FPS = 50


def _geom_object(model: mujoco.MjModel, g: int):
    """(meshcat geometry, 4x4 transform in the body frame) for geom g, or None."""
    import meshcat.geometry as mg

    gtype, size = mujoco.mjtGeom(int(model.geom_type[g])), model.geom_size[g]
    rgba = model.geom_rgba[g]
    color = int(rgba[0] * 255) << 16 | int(rgba[1] * 255) << 8 | int(rgba[2] * 255)
    material = mg.MeshLambertMaterial(color=color, opacity=float(rgba[3]), transparent=bool(rgba[3] < 1))
    local = np.eye(4)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[g])
    local[:3, :3] = rot.reshape(3, 3)
    local[:3, 3] = model.geom_pos[g]
    if gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
        return [(mg.Sphere(float(size[0])), local, material)]
    if gtype == mujoco.mjtGeom.mjGEOM_BOX:
        return [(mg.Box((2 * size[:3]).tolist()), local, material)]
    if gtype in (mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER):
        # meshcat cylinders run along y; MuJoCo's along the geom z axis
        to_y = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=float)
        parts = [(mg.Cylinder(float(2 * size[1]), float(size[0])), local @ to_y, material)]
        if gtype == mujoco.mjtGeom.mjGEOM_CAPSULE:
            for sign in (-1.0, 1.0):
                cap = local.copy()
                cap[:3, 3] = local[:3, 3] + sign * size[1] * local[:3, 2]
                parts.append((mg.Sphere(float(size[0])), cap, material))
        return parts
    if gtype == mujoco.mjtGeom.mjGEOM_PLANE:
        floor = np.eye(4)
        floor[2, 3] = -0.005
        return [(mg.Box([4.0, 4.0, 0.01]), floor, mg.MeshLambertMaterial(color=0xB0B0B0))]
    return None


def build_scene(vis, model: mujoco.MjModel) -> list[str]:
    """Add every geom to ``vis`` under robot/<body>/ (floor under world/); returns body paths."""
    body_paths = []
    for g in range(model.ngeom):
        parts = _geom_object(model, g)
        if parts is None:
            continue
        body = int(model.geom_bodyid[g])
        root = "world" if body == 0 else f"robot/{model.body(body).name}"
        for k, (geometry, local, material) in enumerate(parts):
            node = vis[f"{root}/{model.geom(g).name or f'geom{g}'}_{k}"]
            node.set_object(geometry, material)
            node.set_transform(local)
    for body in range(1, model.nbody):
        body_paths.append(f"robot/{model.body(body).name}")
    return body_paths


def body_transforms(model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, np.ndarray]:
    out = {}
    for body in range(1, model.nbody):
        tf = np.eye(4)
        tf[:3, :3] = data.xmat[body].reshape(3, 3)
        tf[:3, 3] = data.xpos[body]
        out[f"robot/{model.body(body).name}"] = tf
    return out


def playback_frames(model: mujoco.MjModel, qpos: np.ndarray, t: np.ndarray, fps: int = FPS):
    """Yield (time, body transforms) at ``fps`` along a recorded qpos trajectory."""
    data = mujoco.MjData(model)
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.001
    stride = max(1, int(round(1.0 / (fps * dt))))
    for i in range(0, len(t), stride):
        data.qpos[:] = qpos[i]
        mujoco.mj_kinematics(model, data)
        yield float(t[i]), body_transforms(model, data)


def record_html(vis, model, qpos, t, path: Path, fps: int = FPS) -> None:
    from meshcat.animation import Animation

    anim = Animation(default_framerate=fps)
    for frame, (_, tfs) in enumerate(playback_frames(model, qpos, t, fps)):
        with anim.at_frame(vis, frame) as f:
            for name, tf in tfs.items():
                f[name].set_transform(tf)
    vis.set_animation(anim, play=True, repetitions=1)
    path.write_text(vis.static_html())


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim.view", description="Watch a controller walk BRUCE in meshcat.")
    p.add_argument("--controller", default="stand")
    p.add_argument("--duration", type=float, default=10.0, help="seconds")
    p.add_argument("--speed", type=float, default=0.0, help="commanded forward speed [m/s]")
    p.add_argument("--record", default=None, help="write a standalone HTML animation to this file")
    p.add_argument("--no-live", action="store_true", help="with --record: do not play back in the live viewer")
    args = p.parse_args(argv)

    from controllers import registry
    from sim.harness import EpisodeConfig, Simulation, VelocityCommand, run_episode

    try:
        controller = registry.resolve(args.controller)
    except registry.ControllerError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not (args.duration > 0 and math.isfinite(args.duration)) or not math.isfinite(args.speed):
        print(f"error: --duration must be a positive number of seconds and --speed finite, got "
              f"{args.duration}, {args.speed}", file=sys.stderr)
        return 2
    if args.record and not Path(args.record).resolve().parent.is_dir():
        print(f"error: --record {args.record}: its folder does not exist; create it first", file=sys.stderr)
        return 2

    import meshcat

    sim = Simulation()
    result = run_episode(controller,
                         EpisodeConfig(duration_s=args.duration, command=VelocityCommand.constant(args.speed)), sim)
    status = f"fell at {result.fall_time_s:.2f} s ({result.fall_reason})" if result.fell else "did not fall"
    print(f"{args.controller}: simulated {result.record.t[-1] + 0.001:.2f} s, {status}")

    vis = meshcat.Visualizer()
    vis.delete()
    build_scene(vis, sim.model)
    print(f"meshcat: {vis.url()}", flush=True)
    if args.record:
        record_html(vis, sim.model, result.record.qpos, result.record.t, Path(args.record))
        print(f"recorded animation: {args.record}")
    if not (args.record and args.no_live):
        start = time.perf_counter()
        for t_s, tfs in playback_frames(sim.model, result.record.qpos, result.record.t):
            delay = t_s - (time.perf_counter() - start)
            if delay > 0:
                time.sleep(delay)
            for name, tf in tfs.items():
                vis[name].set_transform(tf)
    return 0


if __name__ == "__main__":
    sys.exit(main())
