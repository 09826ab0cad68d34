"""Watch a controller or any training checkpoint walk BRUCE: live in meshcat, as HTML, or as a video.

    python -m sim.view --controller mpc --speed 0.15 --duration 10         # live view, streamed as simulated
    python -m sim.view --checkpoint runs/x --video x.mp4                   # any run folder or checkpoint file
    python -m sim.view --controller ppo --record ppo.html --no-live        # standalone HTML animation

The episode runs through the same harness as every comparison. The live view prints its
URL before simulating and shows the states as they are computed (at real-time pace at most);
the camera follows the robot over a 200 m tiled floor. ``--video`` renders offscreen with
MuJoCo's renderer (see :mod:`sim.video`). ``--keep-open`` leaves the live server up after
the episode until Ctrl-C.
"""

from __future__ import annotations

import argparse
import io
import math
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

FPS = 50
FLOOR_SIZE_M = 200
"""The drawn floor's side; 1 m tiles, so that motion is visible under the following camera."""
CAMERA_PATH = "/Cameras/default"


def _checker_png() -> bytes:
    """2 x 2 tiles of light and dark grey (one texture repeat = 2 m)."""
    from PIL import Image

    px = np.full((64, 64, 3), 200, dtype=np.uint8)
    px[:32, :32] = px[32:, 32:] = 150
    buf = io.BytesIO()
    Image.fromarray(px).save(buf, format="PNG")
    return buf.getvalue()


def camera_transform(base_xy) -> np.ndarray:
    """The meshcat camera rig moved with the robot (it keeps the user's orbit around it)."""
    tf = np.eye(4)
    tf[:2, 3] = base_xy
    return tf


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
        size = FLOOR_SIZE_M
        tiles = mg.ImageTexture(mg.PngImage(_checker_png()), wrap=[1000, 1000], repeat=[size // 2, size // 2])
        return [(mg.Box([size, size, 0.01]), floor, mg.MeshLambertMaterial(map=tiles))]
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


def body_transforms(model: mujoco.MjModel, data: mujoco.MjData, follow_body: int | None = None) -> dict[str, np.ndarray]:
    """Every body's pose, and with ``follow_body`` the camera rig over that body."""
    out = {}
    for body in range(1, model.nbody):
        tf = np.eye(4)
        tf[:3, :3] = data.xmat[body].reshape(3, 3)
        tf[:3, 3] = data.xpos[body]
        out[f"robot/{model.body(body).name}"] = tf
    if follow_body is not None:
        out[CAMERA_PATH] = camera_transform(data.xpos[follow_body, :2])
    return out


def playback_frames(model: mujoco.MjModel, qpos: np.ndarray, t: np.ndarray, fps: int = FPS):
    """Yield (time, body transforms) at ``fps`` along a recorded qpos trajectory."""
    data = mujoco.MjData(model)
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.001
    stride = max(1, int(round(1.0 / (fps * dt))))
    follow = base_body(model)
    for i in range(0, len(t), stride):
        data.qpos[:] = qpos[i]
        mujoco.mj_kinematics(model, data)
        yield float(t[i]), body_transforms(model, data, follow_body=follow)


def base_body(model: mujoco.MjModel) -> int:
    from sim.robot import RobotIndex

    return RobotIndex.of(model).base_body


def record_html(vis, model, qpos, t, path: Path, fps: int = FPS) -> None:
    from meshcat.animation import Animation

    anim = Animation(default_framerate=fps)
    for frame, (_, tfs) in enumerate(playback_frames(model, qpos, t, fps)):
        with anim.at_frame(vis, frame) as f:
            for name, tf in tfs.items():
                f[name].set_transform(tf)
    vis.set_animation(anim, play=True, repetitions=1)
    path.write_text(vis.static_html())


def checkpoint_file(path: str) -> Path:
    """A training run folder (its checkpoint.pt) or a checkpoint file."""
    p = Path(path)
    return p / "checkpoint.pt" if p.is_dir() else p


def main(argv: list[str] | None = None) -> int:
    from controllers import registry

    p = argparse.ArgumentParser(prog="python -m sim.view", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--controller", default="mpc",
                   help=f"a controller: {', '.join(registry.available())}, NAME=CHECKPOINT or package.module:Factory")
    p.add_argument("--checkpoint", default=None,
                   help="a training run folder or checkpoint file to watch (instead of --controller); a checkpoint "
                        "saved with training wheels on runs with its stepping reference")
    p.add_argument("--duration", type=float, default=10.0, help="episode length [s]")
    p.add_argument("--speed", type=float, default=0.15, help="commanded forward speed [m/s]")
    p.add_argument("--vy", type=float, default=0.0, help="commanded lateral speed [m/s]")
    p.add_argument("--yaw-rate", type=float, default=0.0, help="commanded yaw rate [rad/s]")
    p.add_argument("--record", default=None, help="write a standalone HTML animation to this file")
    p.add_argument("--video", default=None, help="render an .mp4 or .gif to this file (offscreen, MuJoCo renderer)")
    p.add_argument("--video-fps", type=int, default=25, help="frames per second of --video")
    p.add_argument("--video-size", default="480x360", help="WIDTHxHEIGHT of --video in pixels")
    p.add_argument("--no-live", action="store_true", help="no live meshcat view (only --record / --video)")
    p.add_argument("--keep-open", action="store_true", help="keep the live view's server up after the episode (Ctrl-C ends)")
    args = p.parse_args(argv)

    from sim.harness import EpisodeConfig, Simulation, VelocityCommand, run_episode

    def fail(message: str) -> int:
        print(f"error: {message}", file=sys.stderr)
        return 2

    name = args.controller
    try:
        if args.checkpoint is not None:
            ckpt = checkpoint_file(args.checkpoint)
            if not ckpt.exists():
                return fail(f"--checkpoint {args.checkpoint}: no checkpoint there (a run folder with checkpoint.pt, "
                            "or a checkpoint file)")
            name = f"policy:{ckpt}"
            controller = registry.resolve("policy", checkpoint=ckpt, allow_assisted=True)
            wheels = controller.diagnostics()
            if wheels.get("reference_scale", 0) > 0 or wheels.get("assist_scale", 0) > 0:
                print(f"note: {ckpt} was saved with training wheels on (reference {wheels['reference_scale']:g}, "
                      f"assist {wheels['assist_scale']:g}): it runs with its reference and without the assist")
        else:
            controller = registry.resolve(name)
    except registry.ControllerError as exc:
        return fail(str(exc))
    if not (args.duration > 0 and math.isfinite(args.duration)):
        return fail(f"--duration must be a positive number of seconds, got {args.duration}")
    if not all(math.isfinite(v) for v in (args.speed, args.vy, args.yaw_rate)) or abs(args.speed) > 1.0:
        return fail(f"--speed / --vy / --yaw-rate must be finite, |speed| <= 1 m/s; got {args.speed}, {args.vy}, "
                    f"{args.yaw_rate}")
    for flag, path, suffixes in (("--record", args.record, (".html",)), ("--video", args.video, (".mp4", ".gif"))):
        if path and not Path(path).resolve().parent.is_dir():
            return fail(f"{flag} {path}: its folder does not exist; create it first")
        if path and Path(path).suffix.lower() not in suffixes:
            return fail(f"{flag} {path}: the file must end in {' or '.join(suffixes)}")
    try:
        width, height = (int(v) for v in args.video_size.lower().split("x"))
        assert 16 <= width <= 1920 and 16 <= height <= 1080 and args.video_fps >= 1
    except (ValueError, AssertionError):
        return fail(f"--video-size must be WIDTHxHEIGHT within 16x16..1920x1080 and --video-fps >= 1, got "
                    f"{args.video_size}, {args.video_fps}")

    sim = Simulation()
    config = EpisodeConfig(duration_s=args.duration, command=VelocityCommand.constant(args.speed, args.vy, args.yaw_rate))
    live = not args.no_live
    vis, on_step = None, None
    if live or args.record:
        import meshcat

        vis = meshcat.Visualizer()
        vis.delete()
        build_scene(vis, sim.model)
        if live:
            print(f"meshcat: {vis.url()}  (open it now: the episode streams as it is simulated)", flush=True)
            on_step = live_stream(vis, sim.model)
    print(f"simulating {args.duration:g} s of {name} at {args.speed:g} m/s ...", flush=True)
    start = time.perf_counter()
    result = run_episode(controller, config, sim, on_step=on_step)
    status = f"fell at {result.fall_time_s:.2f} s ({result.fall_reason})" if result.fell else "did not fall"
    print(f"{name}: simulated {result.record.t[-1] + config.timestep_s:.2f} s in {time.perf_counter() - start:.0f} s, "
          f"{status}")
    if args.record:
        record_html(vis, sim.model, result.record.qpos, result.record.t, Path(args.record))
        print(f"recorded animation: {args.record}")
    if args.video:
        from sim.video import episode_video

        print(f"rendering {args.video} ...", flush=True)
        episode_video(result, sim.model, Path(args.video), fps=args.video_fps, width=width, height=height)
        print(f"video: {args.video}")
    if live and args.keep_open:
        print("live view kept open; Ctrl-C ends", flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return 0


def live_stream(vis, model: mujoco.MjModel, fps: int = FPS):
    """An ``on_step`` for the harness: sends the poses at ``fps``, never ahead of real time."""
    every = max(1, int(round(1.0 / (fps * model.opt.timestep))))
    follow = base_body(model)
    clock = {"start": None, "step": 0}

    def on_step(m, d):
        clock["step"] += 1
        if clock["step"] % every:
            return
        if clock["start"] is None:
            clock["start"] = time.perf_counter() - d.time
        ahead = d.time - (time.perf_counter() - clock["start"])
        if ahead > 0:
            time.sleep(ahead)
        for path, tf in body_transforms(m, d, follow_body=follow).items():
            vis[path].set_transform(tf)

    return on_step


if __name__ == "__main__":
    sys.exit(main())
