"""The Drake engine carries the same robot as MuJoCo: model agreement, actuation, contact, harness."""

import pytest

pytest.importorskip("pydrake", reason="the drake engine needs Drake (installed with the project on Linux x86_64 and macOS arm64)")

import mujoco
import numpy as np
import pinocchio as pin

from controllers.basic import StandController
from sim.drake_engine import DrakeEngine, check_supported, mujoco_collision_pairs
from sim.harness import EpisodeConfig, run_episode
from sim.mujoco_engine import MujocoEngine
from sim.physics import PhysicsVariation
from sim.pinocchio_model import build_pinocchio, q_from_mujoco
from sim.pushes import PushSpec
from sim.robot import KD_LEG, KP_LEG, TORQUE_LIMIT_NM, nominal_qpos, set_leg_actuation


@pytest.fixture(scope="module")
def drake():
    return DrakeEngine()


def random_state(model, rng, height_m=None):
    qpos = nominal_qpos(model)
    qpos[0:3] += rng.uniform(-0.5, 0.5, 3)
    if height_m is not None:
        qpos[2] = height_m
    quat = rng.normal(size=4)
    qpos[3:7] = quat / np.linalg.norm(quat)
    qpos[7:] = rng.uniform(model.jnt_range[1:, 0], model.jnt_range[1:, 1])
    return qpos, rng.normal(size=model.nv)


def test_mass_matrix_com_and_feet_agree_with_mujoco_and_pinocchio(drake):
    """At 20 random configurations: M(q) (Drake's, in MuJoCo's velocity coordinates), the centre of
    mass and the four foot points equal MuJoCo's (and CoM / feet Pinocchio's) to 1e-9."""
    m = drake.model
    d = mujoco.MjData(m)
    robot = build_pinocchio(m)
    pd = robot.new_data()
    plant, ctx = drake.plant, drake.plant_context
    rng = np.random.default_rng(0)
    for _ in range(20):
        qpos, qvel = random_state(m, rng)
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(m, d)
        plant.SetPositionsAndVelocities(ctx, drake.drake_state(qpos, qvel))

        # v_drake = T v_mujoco, column k: Drake's velocity of MuJoCo's unit velocity e_k
        t = np.stack([drake.drake_state(qpos, e)[m.nq:] for e in np.eye(m.nv)], axis=1)
        m_mj = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, m_mj)
        assert np.abs(t.T @ plant.CalcMassMatrix(ctx) @ t - m_mj).max() < 1e-9

        com = plant.CalcCenterOfMassPositionInWorld(ctx)
        q = q_from_mujoco(qpos)
        assert np.abs(com - d.subtree_com[0]).max() < 1e-9
        assert np.abs(com - pin.centerOfMass(robot.model, pd, q)).max() < 1e-9

        pin.framesForwardKinematics(robot.model, pd, q)
        for site, frame in zip(drake.index.foot_sites, robot.foot_frames):
            body = drake._bodies[int(m.site_bodyid[site])]
            p_world = plant.EvalBodyPoseInWorld(ctx, body).multiply(m.site_pos[site].copy())
            assert np.abs(p_world - d.site_xpos[site]).max() < 1e-9
            assert np.abs(p_world - pd.oMf[frame].translation).max() < 1e-9

        back_qpos, back_qvel = drake.mujoco_state(drake.drake_state(qpos, qvel))
        assert np.abs(back_qpos - qpos).max() < 1e-12 and np.abs(back_qvel - qvel).max() < 1e-12


def test_collision_pairs_are_mujocos(drake):
    """Drake's collision candidates are exactly the geom pairs MuJoCo's contype / conaffinity and
    parent filters allow (Drake's MJCF parser does not implement the filters)."""
    inspector = drake.scene_graph.model_inspector()
    name = {gid: n for n, gid in drake._geom.items()}
    drake_pairs = {frozenset((name[a], name[b])) for a, b in inspector.GetCollisionCandidates()}
    expected = mujoco_collision_pairs(drake.model)
    assert drake_pairs == expected
    assert frozenset(("floor", "toe_r")) in expected and frozenset(("floor", "torso")) in expected
    assert frozenset(("thigh_r", "shank_r")) not in expected  # parent and child
    assert frozenset(("thigh_r", "thigh_l")) in expected and frozenset(("torso", "thigh_r")) not in expected


def test_joint_torque_in_is_joint_torque_applied():
    """In the air (no contact), one 1 ms step of Drake from a random state with the PD law
    saturating some joints gives MuJoCo's velocities (MuJoCo's joint friction loss, which Drake
    lacks, set to zero), and the recorded torque is the clamped PD law of the state."""
    drake = DrakeEngine()
    rng = np.random.default_rng(1)
    mj = MujocoEngine()
    for sim in (drake, mj):
        set_leg_actuation(sim.model, "position", index=sim.index)
    mj.model.dof_frictionloss[:] = 0.0
    drake.reset()
    for _ in range(5):
        qpos, qvel = random_state(drake.model, rng, height_m=1.0)
        ctrl = rng.normal(0.0, 2.0, drake.model.nu)
        for sim in (drake, mj):
            sim.data.qpos[:], sim.data.qvel[:], sim.data.ctrl[:] = qpos, qvel, ctrl
        drake.set_state(_state_of(drake, qpos, qvel, ctrl))
        mj.step()
        drake.step()
        idx = drake.index
        q, qd = qpos[idx.leg_qpos], qvel[idx.leg_dof]
        tau = np.clip(KP_LEG * (ctrl[idx.leg_act] - q) - KD_LEG * qd, -TORQUE_LIMIT_NM, TORQUE_LIMIT_NM)
        assert np.abs(tau).max() == TORQUE_LIMIT_NM  # the clamp is exercised
        assert np.abs(drake.data.sensordata[idx.sens_tau] - tau).max() < 1e-12
        assert np.abs(mj.data.sensordata[idx.sens_tau] - tau).max() < 1e-12
        assert np.abs(drake.data.qvel - mj.data.qvel).max() < 1e-9
        assert np.abs(drake.data.qpos - mj.data.qpos).max() < 1e-9


def _state_of(drake, qpos, qvel, ctrl):
    """A drake snapshot of (qpos, qvel, ctrl), no external force."""
    d = drake.data
    return np.concatenate([[0.0], qpos, qvel, ctrl, np.zeros(d.xfrc_applied.size), np.full(drake.model.nsensordata, np.nan),
                           drake.drake_state(qpos, qvel)])


@pytest.fixture(scope="module")
def standing():
    """Both engines after 2 s of the stand controller."""
    out = {}
    for engine in ("mujoco", "drake"):
        result = run_episode(StandController(), EpisodeConfig(duration_s=2.0, engine=engine))
        assert not result.fell and not result.failed
        out[engine] = result
    return out


def test_standing_contact_forces_sum_to_the_weight(standing):
    result = standing["drake"]
    weight_n = result.total_mass_kg * 9.81
    touch = result.record.foot_touch_n[-500:].sum(axis=1)  # the four foot spheres, the last 0.5 s
    assert abs(touch.mean() - weight_n) < 0.01 * weight_n
    assert (touch > 0.9 * weight_n).all()


def test_standing_height_matches_mujoco(standing):
    """The point-contact stiffness is chosen so that the robot stands as high as in MuJoCo."""
    heights = {e: r.record.base_pos[-1000:, 2].mean() for e, r in standing.items()}
    assert abs(heights["drake"] - heights["mujoco"]) < 1e-3


def test_contact_forces_are_the_plants(drake):
    """The touch sensors' sum equals the plant's total contact force on the robot (standing)."""
    result = run_episode(StandController(), EpisodeConfig(duration_s=0.5, engine="drake"), drake)
    assert not result.fell
    total = drake.contact_force_sum_n()
    assert abs(total[2] - drake.data.sensordata[drake.index.sens_touch].sum()) < 0.05 * total[2]


def test_snapshot_continues_the_same_episode():
    config = EpisodeConfig(duration_s=0.6, engine="drake",
                           pushes=(PushSpec(force_n=5.0, direction_deg=90.0, duration_s=0.1, at_s=0.3),))
    full = run_episode(StandController(), config)
    stopped = run_episode(StandController(), config, snapshot_on_push=True)
    resumed = run_episode(None, config, start=stopped.snapshot)
    n = stopped.snapshot.step
    assert n == 300 and np.array_equal(resumed.record.qpos, full.record.qpos[n:])
    assert np.array_equal(resumed.record.tau, full.record.tau[n:])


def test_unsupported_physics_is_refused_in_one_line():
    with pytest.raises(ValueError, match="does not simulate the physics variation joint_friction_nm"):
        run_episode(StandController(), EpisodeConfig(duration_s=0.1, engine="drake",
                                                     physics=PhysicsVariation(joint_friction_nm=0.02)))
    with pytest.raises(ValueError, match="flat floor only"):
        run_episode(StandController(), EpisodeConfig(duration_s=0.1, engine="drake", physics=PhysicsVariation(slope_deg=5.0)))
    check_supported(PhysicsVariation(payload_kg=0.5, motor_strength=0.8, action_latency_s=0.01, friction=0.6))


def test_payload_reaches_drake():
    result = run_episode(StandController(), EpisodeConfig(duration_s=0.3, engine="drake", physics=PhysicsVariation(payload_kg=0.5)))
    touch = result.record.foot_touch_n[-100:].sum(axis=1).mean()
    assert abs(result.total_mass_kg - (MujocoEngine().model.body_subtreemass[0] + 0.5)) < 1e-9
    assert touch > 0.9 * result.total_mass_kg * 9.81


def test_friction_variation_reaches_drake():
    """A friction variation is the friction of every contact in Drake's context, and changes the
    motion: after a 5 N sideways push the robot ends elsewhere at friction 0.05 than at 1."""
    push = (PushSpec(force_n=5.0, direction_deg=90.0, duration_s=0.3, at_s=0.1),)
    end = {}
    for mu in (1.0, 0.05):
        physics = PhysicsVariation(friction=mu) if mu != 1.0 else PhysicsVariation()
        sim = DrakeEngine()
        result = run_episode(StandController(), EpisodeConfig(duration_s=0.5, engine="drake", pushes=push, physics=physics), sim)
        inspector = sim.scene_graph.get_query_output_port().Eval(sim.scene_graph.GetMyContextFromRoot(sim.context)).inspector()
        for gid in sim._geom.values():
            friction = inspector.GetProximityProperties(gid).GetProperty("material", "coulomb_friction")
            assert friction.static_friction() == friction.dynamic_friction() == mu
        end[mu] = result.record.base_pos[-1]
    assert np.linalg.norm(end[1.0] - end[0.05]) > 0.005
