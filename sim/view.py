"""Meshcat scene of the MuJoCo model: geoms, a following camera, live streaming, HTML recording.

The command line that runs a controller and shows it is ``python -m evaluation.view``.
"""

from __future__ import annotations

import io
import time
from pathlib import Path

import mujoco
import numpy as np

FPS = 50
FLOOR_SIZE_M = 200
"""The drawn floor's side; 1 m tiles, so that motion is visible under the following camera."""
CAMERA_PATH = "/Cameras/default"
SCENE_PATH = "/meshcat"
"""The root of everything drawn (robot and floor); the following camera moves it, see :func:`follow_transform`."""
CAMERA_TARGET_HEIGHT_M = 0.3
"""The camera looks at this height over the followed base: mid-height of the 0.6 m robot."""
CAMERA_OFFSET_M = (0.6, -0.5, 0.15)
"""Where the camera starts from its target (world x forward, y left, z up): in front of the robot, to its
right, a little above; 0.8 m away, so that the robot fills some 60 % of the view's height."""


def _checker_png() -> bytes:
    """2 x 2 tiles of light and dark grey (one texture repeat = 2 m)."""
    from PIL import Image

    px = np.full((64, 64, 3), 200, dtype=np.uint8)
    px[:32, :32] = px[32:, 32:] = 150
    buf = io.BytesIO()
    Image.fromarray(px).save(buf, format="PNG")
    return buf.getvalue()


def follow_transform(base_xy) -> np.ndarray:
    """The shift of the drawn scene (``SCENE_PATH``) that puts the camera target over ``base_xy`` at the origin.

    meshcat 0.3's orbit controls always look at the world origin (``lookAt`` takes world coordinates, whatever
    the camera rig's transform), so the camera follows the robot by moving the scene under it instead; the
    user's orbit, zoom and pan then turn around the robot as usual.
    """
    tf = np.eye(4)
    tf[:2, 3] = -np.asarray(base_xy, dtype=float)
    tf[2, 3] = -CAMERA_TARGET_HEIGHT_M
    return tf


def frame_camera(vis, base_xy=(0.0, 0.0)) -> None:
    """Aim the meshcat camera at the robot from ``CAMERA_OFFSET_M`` (meshcat's default is 3 m away, at the floor).

    The camera object lives in meshcat's y-up frame ``<rig>/rotated`` (rotated +90 deg about x), where the
    world offset (x, y, z) is (x, z, -y). meshcat's own grid and axes are hidden: they stay at the origin,
    which is the camera target at the robot's mid-height, not the floor.
    """
    x, y, z = CAMERA_OFFSET_M
    vis[SCENE_PATH].set_transform(follow_transform(base_xy))
    vis[CAMERA_PATH].set_transform(np.eye(4))
    vis[f"{CAMERA_PATH}/rotated/<object>"].set_property("position", [x, z, -y])
    for helper in ("/Grid", "/Axes"):
        vis[helper].set_property("visible", False)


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
    if gtype == mujoco.mjtGeom.mjGEOM_HFIELD:
        return [(_height_field_mesh(model, int(model.geom_dataid[g])), local, material)]
    if gtype == mujoco.mjtGeom.mjGEOM_PLANE:
        floor = np.eye(4)
        floor[2, 3] = -0.005
        floor = local @ floor  # a sloped floor is a rotated plane
        size = FLOOR_SIZE_M
        tiles = mg.ImageTexture(mg.PngImage(_checker_png()), wrap=[1000, 1000], repeat=[size // 2, size // 2])
        return [(mg.Box([size, size, 0.01]), floor, mg.MeshLambertMaterial(map=tiles))]
    return None


HFIELD_VIEW_STRIDE = 4
"""Every this many height-field samples become a mesh vertex (a browser draws ~25k of them smoothly)."""


def _height_field_mesh(model: mujoco.MjModel, h: int):
    """A triangle mesh of height field h in its geom's frame (MuJoCo: elevation = data * size[2])."""
    import meshcat.geometry as mg

    nrow, ncol = int(model.hfield_nrow[h]), int(model.hfield_ncol[h])
    half_x, half_y, top = model.hfield_size[h, :3]
    z = model.hfield_data[model.hfield_adr[h]: model.hfield_adr[h] + nrow * ncol].reshape(nrow, ncol)
    rows, cols = np.arange(0, nrow, HFIELD_VIEW_STRIDE), np.arange(0, ncol, HFIELD_VIEW_STRIDE)
    z = z[np.ix_(rows, cols)] * top
    x = np.linspace(-half_x, half_x, ncol)[cols]
    y = np.linspace(-half_y, half_y, nrow)[rows]
    xx, yy = np.meshgrid(x, y)
    vertices = np.stack([xx, yy, z], axis=-1).reshape(-1, 3)
    r, c = len(rows), len(cols)
    corner = (np.arange(r - 1)[:, None] * c + np.arange(c - 1)[None, :]).ravel()
    faces = np.concatenate([np.stack([corner, corner + 1, corner + c + 1], axis=1),
                            np.stack([corner, corner + c + 1, corner + c], axis=1)])
    return mg.TriangularMeshGeometry(vertices, faces)


def build_scene(vis, model: mujoco.MjModel) -> list[str]:
    """Add every geom to ``vis`` under robot/<body>/ (floor under world/), frame the camera; returns body paths."""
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
    frame_camera(vis)
    return body_paths


def body_transforms(model: mujoco.MjModel, data: mujoco.MjData, follow_body: int | None = None) -> dict[str, np.ndarray]:
    """Every body's pose, and with ``follow_body`` the scene shift that keeps the camera on that body."""
    out = {}
    for body in range(1, model.nbody):
        tf = np.eye(4)
        tf[:3, :3] = data.xmat[body].reshape(3, 3)
        tf[:3, 3] = data.xpos[body]
        out[f"robot/{model.body(body).name}"] = tf
    if follow_body is not None:
        out[SCENE_PATH] = follow_transform(data.xpos[follow_body, :2])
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
