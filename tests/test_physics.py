"""Physics variations change what MuJoCo computes, and nominal physics changes nothing."""

import json

import mujoco
import numpy as np
import pytest

from controllers.basic import StandController
from evaluation.robustness import main as robustness_main
from evaluation.trials import TrialSpec, run_trial
from sim.harness import EpisodeConfig, run_episode
from sim.mujoco_engine import MujocoEngine
from sim.physics import PhysicsVariation, apply_variation, parse_variation


def varied(variation: PhysicsVariation) -> MujocoEngine:
    sim = MujocoEngine(variation.timestep_s or 0.001)
    sim.configure(StandController())
    apply_variation(sim.model, variation, sim.index)
    sim.reset()
    return sim


def settle(sim: MujocoEngine, steps: int = 300) -> None:
    sim.data.ctrl[sim.index.leg_act] = sim.data.qpos[sim.index.leg_qpos]
    for _ in range(steps):
        mujoco.mj_step(sim.model, sim.data)


def test_friction_reaches_the_contacts_and_mass_and_gains_change():
    sim = varied(PhysicsVariation(friction=0.3))
    settle(sim)
    foot_floor = [c for c in sim.data.contact[: sim.data.ncon]
                  if sim.index.floor_geom in (c.geom1, c.geom2)]
    assert foot_floor and all(c.friction[0] == pytest.approx(0.3) for c in foot_floor)
    nominal = varied(PhysicsVariation())
    heavy = varied(PhysicsVariation(payload_kg=1.0))
    assert heavy.model.body_subtreemass[0] == pytest.approx(nominal.model.body_subtreemass[0] + 1.0)
    weak = varied(PhysicsVariation(motor_strength=0.8, torque_limit_factor=0.5))
    act = nominal.index.leg_act
    np.testing.assert_allclose(weak.model.actuator_gainprm[act, 0], 0.8 * nominal.model.actuator_gainprm[act, 0])
    np.testing.assert_allclose(weak.model.actuator_biasprm[act, 2], 0.8 * nominal.model.actuator_biasprm[act, 2])
    np.testing.assert_allclose(weak.model.actuator_forcerange[act], 0.5 * nominal.model.actuator_forcerange[act])
    soft = varied(PhysicsVariation(floor_timeconst_s=0.05, joint_friction_nm=0.05, armature_kgm2=0.02, integrator="rk4"))
    assert soft.model.geom_solref[soft.index.floor_geom, 0] == 0.05
    assert np.all(soft.model.dof_frictionloss[soft.index.leg_dof] == 0.05)
    assert np.all(soft.model.dof_armature[soft.index.leg_dof] == 0.02)
    assert soft.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4


def test_wind_latency_and_noise_act_in_the_harness():
    calm = run_episode(StandController(), EpisodeConfig(duration_s=1.0))
    windy = run_episode(StandController(), EpisodeConfig(duration_s=1.0, physics=PhysicsVariation(wind_force_x_n=5.0)))
    assert windy.record.qvel[-200:, 0].mean() > calm.record.qvel[-200:, 0].mean() + 0.01  # pushed forward

    class Recorder(StandController):
        def act(self, obs):
            self.seen.append(obs.q.copy())
            return super().act(obs)

    def seen(physics):
        ctrl = Recorder()
        ctrl.seen = []
        run_episode(ctrl, EpisodeConfig(duration_s=0.3, init_joint_noise_rad=0.05, physics=physics))
        return np.array(ctrl.seen)

    plain, noisy = seen(PhysicsVariation()), seen(PhysicsVariation(sensor_noise_scale=1.0))
    assert 0.01 < np.std(noisy - plain) < 0.06  # 0.03 rad joint-angle noise
    late = seen(PhysicsVariation(sensor_latency_s=0.05))
    assert not np.allclose(late, plain)


def test_nominal_physics_reproduces_the_ordinary_trial_bit_for_bit():
    spec = TrialSpec(controller="stand", speed_cmd_mps=0.0, run=0, seed=0, duration_s=1.0, warmup_s=0.5)
    explicit = TrialSpec(controller="stand", speed_cmd_mps=0.0, run=0, seed=0, duration_s=1.0, warmup_s=0.5,
                         physics=PhysicsVariation().changes())
    assert spec.key == explicit.key
    a, b = run_trial(spec), run_trial(explicit)
    for k in ("speed_mean_mps", "power_mean_w", "energy_j", "body_height_mean_m"):
        assert a[k] == b[k]
    changed = run_trial(TrialSpec(controller="stand", speed_cmd_mps=0.0, run=0, seed=0, duration_s=1.0, warmup_s=0.5,
                                  physics={"payload_kg": 0.5}))
    assert changed["physics"] == {"payload_kg": 0.5} and changed["total_mass_kg"] == pytest.approx(a["total_mass_kg"] + 0.5)


def test_bad_variations_are_one_line_errors(capsys, tmp_path):
    for bad in ("frictions=1", "friction", "friction=-1", "motor_strength=abc", "integrator=leapfrog"):
        assert robustness_main(["--controllers", "stand", "--vary", bad, "--out", str(tmp_path / "r")]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error:") and len(err.splitlines()) == 1, err
    with pytest.raises(ValueError):
        parse_variation("timestep_s=0")


def test_robustness_command_writes_table_and_figures_and_resumes(tmp_path, capsys):
    out = tmp_path / "rob"
    argv = ["--controllers", "stand,zero", "--speed", "0.1", "--runs", "1", "--duration", "1", "--warmup", "0.5",
            "--vary", "friction=0.5", "--vary", "timestep_s=0.002", "--jobs", "1", "--out", str(out)]
    assert robustness_main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert [r["condition"] for r in summary["rows"]] == ["nominal", "friction=0.5", "timestep_s=0.002"] * 2
    zero = [r for r in summary["rows"] if r["controller"] == "zero"]
    assert all(r["falls"] == 1 for r in zero)
    assert (out / "robustness_stand.png").exists() and "| stand | friction=0.5 |" in (out / "table.md").read_text()
    capsys.readouterr()
    assert robustness_main(argv) == 0
    assert "resuming: 6 of 6" in capsys.readouterr().err
