"""Offscreen videos of a recorded episode with MuJoCo's own renderer.

A camera tracks the base from the side and front; every frame carries the controller, the
commanded and the measured (1 s running mean) forward speed and the time. ``.mp4`` is
written with the ffmpeg binary of ``imageio-ffmpeg``, ``.gif`` with Pillow. On a machine
without a display the renderer uses EGL (``MUJOCO_GL=egl``, needs the GPU or Mesa EGL
driver, e.g. ``libegl1`` on Debian / Ubuntu) unless ``MUJOCO_GL`` says otherwise
(``osmesa`` needs ``libosmesa6``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

import mujoco

from sim.files import atomic_path
from sim.robot import RobotIndex

VIDEO_SUFFIXES = (".mp4", ".gif")


def _headless_gl() -> None:
    """Without a display and without MUJOCO_GL, render through EGL. MuJoCo picks its GL
    backend when it is first imported, so the choice is made here instead."""
    if os.environ.get("DISPLAY") or os.environ.get("MUJOCO_GL"):
        return
    os.environ["MUJOCO_GL"] = "egl"
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from mujoco.egl import GLContext
    from mujoco.rendering.classic import gl_context

    gl_context.GLContext = GLContext


def tracking_camera(model: mujoco.MjModel, body: int, distance_m: float = 1.3, azimuth_deg: float = 135.0,
                    elevation_deg: float = -15.0) -> mujoco.MjvCamera:
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid = body
    cam.distance, cam.azimuth, cam.elevation = distance_m, azimuth_deg, elevation_deg
    return cam


def render_frames(model: mujoco.MjModel, qpos: np.ndarray, t: np.ndarray, *, body: int, fps: int = 25,
                  width: int = 480, height: int = 360, labels=None):
    """Yield RGB frames (height, width, 3) at ``fps`` along a recorded qpos trajectory;
    ``labels(i)`` gives the overlay text for record step i."""
    data = mujoco.MjData(model)
    dt = float(t[1] - t[0]) if len(t) > 1 else model.opt.timestep
    stride = max(1, int(round(1.0 / (fps * dt))))
    cam = tracking_camera(model, body)
    _headless_gl()
    with mujoco.Renderer(model, height, width) as renderer:
        for i in range(0, len(t), stride):
            data.qpos[:] = qpos[i]
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=cam)
            frame = renderer.render()
            yield overlay(frame, labels(i)) if labels is not None else frame


def overlay(frame: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img)
    draw.rectangle((0, 0, img.width, 18), fill=(0, 0, 0))
    draw.text((6, 3), text, fill=(255, 255, 255))
    return np.asarray(img)


def write_video(frames, path: Path, fps: int) -> Path:
    """Write frames to ``path`` (.mp4 or .gif) through a temporary file (atomic)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"video file {path} must end in {' or '.join(VIDEO_SUFFIXES)}")
    with atomic_path(path, suffix=f".tmp{suffix}") as tmp:
        if suffix == ".gif":
            from PIL import Image

            images = [Image.fromarray(f).convert("P", palette=Image.Palette.ADAPTIVE, colors=128) for f in frames]
            if not images:
                raise ValueError("no frames to write")
            images[0].save(tmp, save_all=True, append_images=images[1:], duration=int(round(1000 / fps)), loop=0,
                           optimize=True)
        else:
            import imageio_ffmpeg

            frames = iter(frames)
            first = next(frames)
            writer = imageio_ffmpeg.write_frames(str(tmp), (first.shape[1], first.shape[0]), fps=fps, quality=7,
                                                 macro_block_size=8, ffmpeg_log_level="error")
            writer.send(None)
            writer.send(np.ascontiguousarray(first))
            for f in frames:
                writer.send(np.ascontiguousarray(f))
            writer.close()
    return path


def episode_video(result, model: mujoco.MjModel, path: Path, **kwargs) -> Path:
    """Render a harness :class:`sim.harness.EpisodeResult` to ``path`` (see :func:`record_video`)."""
    rec = result.record
    return record_video(result.controller, rec.t, rec.qpos, rec.command, model, path, **kwargs)


def record_video(name: str, t: np.ndarray, qpos: np.ndarray, command: np.ndarray, model: mujoco.MjModel, path: Path, *,
                 fps: int = 25, width: int = 480, height: int = 360, max_s: float | None = None) -> Path:
    """Render a recorded trajectory (per physics step: time, qpos, command) to ``path``,
    the first ``max_s`` seconds of it if given."""
    if max_s is not None:
        keep = t <= t[0] + max_s
        t, qpos, command = t[keep], qpos[keep], command[keep]
    body = RobotIndex.of(model).base_body
    return write_video(render_frames(model, qpos, t, body=body, fps=fps, width=width, height=height,
                                     labels=speed_labels(name, t, qpos, command)), path, fps)


def speed_labels(name: str, t: np.ndarray, qpos: np.ndarray, command: np.ndarray):
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.001
    window = max(1, int(round(1.0 / dt)))

    def label(i: int) -> str:
        j = max(0, i - window)
        speed = (qpos[i, 0] - qpos[j, 0]) / max((i - j) * dt, dt)
        return f"{name}   command {command[i, 0]:.2f} m/s   speed {speed:.2f} m/s   t {t[i]:5.1f} s"

    return label
