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


def test_camera_follows_the_base():
    model = load_model()
    data = mujoco.MjData(model)
    data.qpos[:] = nominal_qpos(model)
    data.qpos[0] = 3.0
    mujoco.mj_kinematics(model, data)
    from sim.view import CAMERA_TARGET_HEIGHT_M, SCENE_PATH, base_body

    tfs = body_transforms(model, data, follow_body=base_body(model))
    # the drawn scene is shifted so that the camera target (the origin meshcat looks at) sits over the base
    target = tfs[SCENE_PATH] @ np.append(data.xpos[base_body(model)][:2], [CAMERA_TARGET_HEIGHT_M, 1.0])
    assert np.allclose(target[:3], 0.0)
    assert tfs[SCENE_PATH][0, 3] == pytest.approx(-3.0)


def test_a_video_of_any_training_run_renders_the_robot(tmp_path, capsys):
    from PIL import Image

    from controllers.eco_policy.train import main as train_main
    from evaluation.view import main as view_main

    run = tmp_path / "run"
    assert train_main(["--algo", "ppo", "--iterations", "1", "--num-envs", "16", "--steps-per-env", "4",
                       "--actor-hidden", "16", "--critic-hidden", "16", "--obs-frames", "3", "--no-progress",
                       "--out", str(run)]) == 0
    gif = tmp_path / "x.gif"
    assert view_main(["--checkpoint", str(run), "--duration", "0.4", "--no-live", "--video", str(gif),
                      "--video-fps", "10", "--video-size", "160x120"]) == 0
    assert "training wheels on" in capsys.readouterr().out
    frames = Image.open(gif)
    assert frames.n_frames == 4
    pixels = np.asarray(frames.convert("RGB"), dtype=float)
    assert pixels.shape == (120, 160, 3) and pixels.std() > 10  # not blank: floor tiles, robot, sky
    assert view_main(["--checkpoint", str(tmp_path / "nothing"), "--no-live"]) == 2
    assert view_main(["--controller", "stand", "--no-live", "--video", str(tmp_path / "x.avi")]) == 2
