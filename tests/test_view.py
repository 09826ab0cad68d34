import base64
import re

import mujoco
import numpy as np
import pytest

meshcat = pytest.importorskip("meshcat")
umsgpack = pytest.importorskip("umsgpack")

from sim.robot import load_model, nominal_qpos
from sim.view import body_transforms, build_scene, record_html


def test_robot_bodies_reach_the_meshcat_scene(tmp_path):
    model = load_model()
    vis = meshcat.Visualizer()
    vis.delete()
    build_scene(vis, model)
    qpos = np.tile(nominal_qpos(model), (20, 1))
    record_html(vis, model, qpos, np.arange(20) * 0.001, tmp_path / "anim.html", fps=1000)
    html = (tmp_path / "anim.html").read_text()
    paths = set()
    for blob in re.findall(r"base64,([A-Za-z0-9+/=]+)", html):
        try:
            cmd = umsgpack.unpackb(base64.b64decode(blob))
        except Exception:  # not every embedded blob is a scene command
            continue
        if isinstance(cmd, dict):
            paths.add(cmd.get("path", ""))
    for body in ("base_link", "hip_pitch_link_r", "ankle_pitch_link_l", "elbow_pitch_link_r"):
        assert any(f"robot/{body}" in p for p in paths), body
    assert any(p.startswith("/meshcat/world") for p in paths)  # the floor


def test_body_transforms_follow_kinematics():
    model = load_model()
    data = mujoco.MjData(model)
    data.qpos[:] = nominal_qpos(model)
    mujoco.mj_kinematics(model, data)
    tfs = body_transforms(model, data)
    assert np.allclose(tfs["robot/base_link"][:3, 3], data.qpos[:3])
