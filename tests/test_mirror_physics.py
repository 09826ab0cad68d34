"""The mirror map on joint angles is the mirror image of the robot in MuJoCo."""

import mujoco
import numpy as np

from controllers.eco_policy import spec
from sim.robot import FOOT_POINTS, RobotIndex, load_model, nominal_qpos


def test_mirrored_joint_state_is_the_mirror_image_of_the_robot():
    model = load_model()
    data = mujoco.MjData(model)
    idx = RobotIndex.of(model)
    rng = np.random.default_rng(0)
    q = nominal_qpos(model)
    q[idx.leg_qpos] += rng.uniform(-0.3, 0.3, 10)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    feet = data.site_xpos[idx.foot_sites].copy()
    knees = np.array([data.body(f"knee_pitch_link_{s}").xpos for s in ("r", "l")])

    q_m = q.copy()
    q_m[idx.leg_qpos] = spec.mirror_action(q[idx.leg_qpos])
    data.qpos[:] = q_m
    mujoco.mj_kinematics(model, data)
    feet_m = data.site_xpos[idx.foot_sites]
    knees_m = np.array([data.body(f"knee_pitch_link_{s}").xpos for s in ("r", "l")])

    reflect = np.array([1.0, -1.0, 1.0])
    swap = [FOOT_POINTS.index(n.replace("_r", "_x").replace("_l", "_r").replace("_x", "_l")) for n in FOOT_POINTS]
    assert np.allclose(feet_m, feet[swap] * reflect, atol=1e-9)
    assert np.allclose(knees_m, knees[::-1] * reflect, atol=1e-9)
