"""Watch a controller or any training checkpoint walk BRUCE: live in meshcat, as HTML, or as a video.

    python -m evaluation.view --controller mpc --speed 0.15 --duration 10         # live view, streamed as simulated
    python -m evaluation.view --checkpoint runs/x --video x.mp4                   # any run folder or checkpoint file
    python -m evaluation.view --controller ppo --record ppo.html --no-live        # standalone HTML animation

The episode runs through the same harness as every comparison. The live view prints its
URL before simulating and shows the states as they are computed (at real-time pace at most);
the camera follows the robot over a 200 m tiled floor. ``--video`` renders offscreen with
MuJoCo's renderer (see :mod:`sim.video`). ``--keep-open`` leaves the live server up after
the episode until Ctrl-C (or SIGTERM; both stop meshcat's server process too).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from pathlib import Path

from sim.view import build_scene, live_stream, record_html


def checkpoint_file(path: str) -> Path:
    """A training run folder (its checkpoint.pt) or a checkpoint file."""
    p = Path(path)
    return p / "checkpoint.pt" if p.is_dir() else p


def main(argv: list[str] | None = None) -> int:
    from controllers import registry

    p = argparse.ArgumentParser(prog="python -m evaluation.view", description=__doc__.split("\n\n")[0],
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
    p.add_argument("--vary", action="append", default=[], metavar="NAME=VALUE",
                   help="a physics variation or terrain for the episode (repeatable; e.g. slope_deg=3, roughness_m=0.01; "
                        "the names of python -m evaluation.robustness)")
    p.add_argument("--record", default=None, help="write a standalone HTML animation to this file")
    p.add_argument("--video", default=None, help="render an .mp4 or .gif to this file (offscreen, MuJoCo renderer)")
    p.add_argument("--video-fps", type=int, default=25, help="frames per second of --video")
    p.add_argument("--video-size", default="480x360", help="WIDTHxHEIGHT of --video in pixels")
    p.add_argument("--no-live", action="store_true", help="no live meshcat view (only --record / --video)")
    p.add_argument("--keep-open", action="store_true", help="keep the live view's server up after the episode (Ctrl-C ends)")
    args = p.parse_args(argv)

    from sim.harness import EpisodeConfig, VelocityCommand, run_episode
    from sim.mujoco_engine import MujocoEngine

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

    from sim.physics import PhysicsVariation, parse_variation

    try:
        changes = {}
        for text in args.vary:
            field, values = parse_variation(text)
            if len(values) != 1:
                return fail(f"--vary {text}: give one value")
            changes[field] = values[0]
        physics = PhysicsVariation(**changes)
    except (ValueError, TypeError) as exc:
        return fail(str(exc))
    sim = MujocoEngine(terrain=physics.terrain)
    config = EpisodeConfig(duration_s=args.duration, command=VelocityCommand.constant(args.speed, args.vy, args.yaw_rate),
                           physics=physics)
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


def command() -> int:
    """``python -m evaluation.view`` and ``bruce-view``: :func:`main`, and a terminated view exits like
    Ctrl-C, through atexit, which stops meshcat's server process (it runs in its own session, so it
    would outlive a plain SIGTERM)."""
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    return main()


if __name__ == "__main__":
    sys.exit(command())
