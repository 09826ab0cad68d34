"""Nominal runs are samples: each starts from its own seeded perturbation of the initial state."""

import numpy as np

from controllers.basic import StandController
from evaluation.trials import TrialSpec, episode_config
from sim.harness import EpisodeConfig, run_episode


def _spec(run: int) -> TrialSpec:
    return TrialSpec(controller="stand", speed_cmd_mps=0.0, run=run, seed=run, duration_s=0.3)


def test_two_nominal_runs_start_from_different_states_and_a_run_repeats_exactly():
    a, b, again = (run_episode(StandController(), episode_config(_spec(r))) for r in (0, 1, 0))
    ra, rb = a.record, b.record
    assert not np.allclose(ra.base_linvel[0, :2], rb.base_linvel[0, :2])  # horizontal base velocity
    assert ra.t[0] != rb.t[0]  # the controller starts after a hold of its own length
    assert 0.0 <= min(ra.t[0], rb.t[0]) and max(ra.t[0], rb.t[0]) <= TrialSpec.init_hold_max_s + 1e-9
    assert not np.allclose(ra.q_leg[0], rb.q_leg[0])
    np.testing.assert_array_equal(again.record.qpos, ra.qpos)


def test_the_base_velocity_perturbation_stays_within_its_bound():
    for seed in range(5):
        result = run_episode(StandController(), EpisodeConfig(duration_s=0.01, init_base_velocity_mps=0.02, seed=seed))
        v0 = result.record.base_linvel[0]
        assert np.abs(v0[:2]).max() <= 0.02 + 1e-3 and 0 < np.abs(v0[:2]).max()


def test_an_unperturbed_episode_is_the_same_as_before():
    """Without the new perturbations the harness draws nothing more: the old episodes repeat."""
    plain = run_episode(StandController(), EpisodeConfig(duration_s=0.2, init_joint_noise_rad=0.02, seed=3))
    assert plain.record.t[0] == 0.0 and np.all(plain.record.base_linvel[0] == 0.0)


def test_trials_made_before_the_initial_state_perturbation_are_not_reused():
    identity = _spec(0).identity()
    assert identity["init_base_velocity_mps"] > 0 and identity["init_hold_max_s"] > 0
    old = {k: v for k, v in identity.items() if k not in ("init_base_velocity_mps", "init_hold_max_s")}
    from evaluation.trials import digest

    assert _spec(0).key != digest(old)
