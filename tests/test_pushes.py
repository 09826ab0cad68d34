import math

import mujoco
import numpy as np
import pytest

from sim.pushes import PushApplier, PushSpec, foot_in_contact, is_liftoff
from sim.robot import RobotIndex, load_model, nominal_qpos


def linear_momentum(model, data):
    mujoco.mj_subtreeVel(model, data)
    return model.body_subtreemass[1] * data.subtree_linvel[1].copy()


@pytest.mark.parametrize("direction_deg", [0.0, 45.0, 90.0, 225.0])
def test_push_changes_momentum_by_force_times_duration(direction_deg):
    model = load_model()
    model.opt.gravity[:] = 0.0
    model.geom_contype[:] = 0
    model.geom_conaffinity[:] = 0
    data = mujoco.MjData(model)
    idx = RobotIndex.of(model)
    data.qpos[:] = nominal_qpos(model)
    data.qpos[2] = 1.0
    yaw = 0.3
    data.qpos[3:7] = [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]
    mujoco.mj_forward(model, data)
    spec = PushSpec(force_n=20.0, direction_deg=direction_deg, duration_s=0.1, at_s=0.05)
    push = PushApplier(spec, idx)
    p0 = linear_momentum(model, data)
    for _ in range(300):
        push.step(model, data, (False, False))
        mujoco.mj_step(model, data)
    dp = linear_momentum(model, data) - p0
    angle = yaw + math.radians(direction_deg)
    expected = spec.impulse_ns * np.array([math.cos(angle), math.sin(angle), 0.0])
    assert np.linalg.norm(dp - expected) <= 0.02 * spec.impulse_ns
    assert push.start_s == pytest.approx(0.05, abs=1e-9)
    assert np.allclose(data.xfrc_applied, 0.0)


def test_liftoff_events():
    both, right_only, left_only = (True, True), (True, False), (False, True)
    assert is_liftoff(both, right_only, "left")
    assert not is_liftoff(both, right_only, "right")
    assert is_liftoff(both, left_only, "right")
    assert not is_liftoff(right_only, right_only, "left")  # not after double support
    assert foot_in_contact(np.array([0.0, 5.0, 0.0, 0.0])) == (True, False)


def test_bad_push_spec():
    with pytest.raises(ValueError, match="trigger"):
        PushSpec(10, 0, 0.1, trigger="whenever")
    with pytest.raises(ValueError):
        PushSpec(10, 0, 0.0)
