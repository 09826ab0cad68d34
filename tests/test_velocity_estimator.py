"""The concurrent velocity estimator: it learns the velocity by regression, a started actor
acts as its start did, and the checkpoint runs in the harness and exports with it."""

import onnxruntime
import pytest
import torch

from controllers.eco_policy import spec
from controllers.eco_policy.networks import ActorCritic
from controllers.eco_policy.policy import PolicyController, export, load_checkpoint
from controllers.eco_policy.train import main as train_main
from controllers.eco_policy.training.algorithms import AlgoConfig, Batch, ConstrainedPPO
from sim.harness import EpisodeConfig, VelocityCommand, run_episode
from tests.test_train import SMALL, rows

OBS, CRITIC_OBS = 3 * spec.OBS_FRAME, 2 * spec.CRITIC_FRAME


def estimator_batch(samples: int = 2048) -> tuple[ActorCritic, Batch]:
    """A policy with an estimator and a batch whose true velocity is a fixed function of the
    observation (as leg odometry makes it one of the joint history)."""
    g = torch.Generator().manual_seed(1)
    torch.manual_seed(1)
    policy = ActorCritic(OBS, CRITIC_OBS, spec.ACTIONS, (32, 32), (32, 32), init_std=0.5, estimator_hidden=(64, 64))
    obs = torch.randn(samples, OBS, generator=g)
    policy.obs_norm.update(obs)
    critic_obs = torch.randn(samples, CRITIC_OBS, generator=g)
    mixing = torch.randn(OBS, 3, generator=g) / OBS**0.5
    velocity = torch.tanh(obs @ mixing)
    with torch.no_grad():
        dist = policy.distribution(obs)
        actions = dist.sample()
        batch = Batch(obs, critic_obs, actions, dist.log_prob(actions).sum(-1), policy.value(critic_obs),
                      torch.zeros(samples), torch.zeros(samples), torch.zeros(samples), estimator_target=torch.cat([velocity, torch.zeros(samples, 2)], -1))
    return policy, batch


def estimate_error(policy: ActorCritic, batch: Batch) -> float:
    with torch.no_grad():
        return float((policy.estimator(policy.obs_norm(batch.obs)) - batch.estimator_target[:, :3]).square().mean())


def test_the_estimator_learns_the_velocity_in_the_update_and_the_actor_reads_its_estimate():
    policy, batch = estimator_batch()
    learner = ConstrainedPPO(policy, AlgoConfig(algo="ppo", use_mirror=False, learning_rate=3e-3, schedule="fixed"))
    before = estimate_error(policy, batch)
    for _ in range(30):
        learner.update(batch, 1.0, 0.0, generator=torch.Generator().manual_seed(0))
    assert estimate_error(policy, batch) < 0.3 * before
    x = policy.obs_norm(batch.obs[:4])
    with torch.no_grad():
        assert torch.allclose(policy.actor_input(x)[:, OBS:], policy.estimator(x))
        assert torch.allclose(policy.action_mean(batch.obs[:4]), policy.actor(policy.actor_input(x)))


def test_the_estimator_is_trained_by_regression_only():
    """The actor's loss does not reach the estimator: with the regression loss off, it stays."""
    policy, batch = estimator_batch(256)
    learner = ConstrainedPPO(policy, AlgoConfig(algo="ppo", estimator_coef=0.0, use_mirror=False))
    before = {k: v.clone() for k, v in policy.estimator.state_dict().items()}
    batch.advantages = torch.randn(256)
    learner.update(batch, 1.0, 0.0, generator=torch.Generator().manual_seed(0))
    assert all(torch.equal(before[k], v) for k, v in policy.estimator.state_dict().items())


def test_an_actor_started_without_the_estimate_acts_as_before():
    torch.manual_seed(0)
    start = ActorCritic(OBS, CRITIC_OBS, spec.ACTIONS, (32, 16), (32,))
    start.obs_norm.update(torch.randn(64, OBS) * 3)
    with torch.no_grad():
        start.actor[-1].weight.normal_()
    widened = ActorCritic(OBS, CRITIC_OBS, spec.ACTIONS, (32, 16), (32,), estimator_hidden=(16,))
    widened.start_from(start)
    obs = torch.randn(8, OBS) * 3
    with torch.no_grad():
        assert torch.allclose(widened.action_mean(obs), start.action_mean(obs), atol=1e-6)
        assert widened.actor[0].weight[:, OBS:].abs().max() == 0


def test_a_run_with_the_estimator_logs_its_error_and_its_checkpoint_runs_and_exports(tmp_path):
    out = tmp_path / "run"
    assert train_main(["--algo", "eco", "--iterations", "2", "--no-curriculum", "--algo.velocity-estimator", "true",
                       "--out", str(out), *SMALL]) == 0
    log = rows(out / "progress.csv")
    assert all(0.0 <= float(r["estimator_vx_error_mps"]) < 5.0 and 0.0 <= float(r["estimator_pitch_error_rad"]) < 1.0 for r in log)
    policy, cfg = load_checkpoint(out / "checkpoint.pt")
    assert policy.estimator is not None and cfg["algo"]["velocity_estimator"]
    controller = PolicyController("eco", checkpoint=out / "checkpoint.pt")
    result = run_episode(controller, EpisodeConfig(duration_s=0.3, command=VelocityCommand.constant(0.1)))
    assert len(result.record.t) > 0
    paths = export(out / "checkpoint.pt", tmp_path / "export")
    scripted = torch.jit.load(str(paths["torchscript"]))
    obs = torch.randn(3, 15 * spec.OBS_FRAME)
    with torch.no_grad():
        expected = scripted(obs)
        from sim.robot import NOMINAL_LEG_Q
        direct = torch.as_tensor(NOMINAL_LEG_Q, dtype=torch.float32) + spec.ACTION_SCALE * policy.action_mean(obs).clamp(-18, 18)
    assert torch.allclose(expected, direct, atol=1e-5)
    onnx = onnxruntime.InferenceSession(str(paths["onnx"]))  # a batch of 3, as a robot's software would run it
    assert torch.allclose(torch.as_tensor(onnx.run(None, {"obs": obs.numpy()})[0]), direct, atol=1e-5)
    assert not any("critic" in name for name in torch.jit.load(str(paths["torchscript"])).state_dict())


def test_an_estimated_imu_bias_is_removed_from_every_frame_the_actor_reads():
    torch.manual_seed(0)
    policy = ActorCritic(OBS, CRITIC_OBS, spec.ACTIONS, (16,), (16,), estimator_hidden=(16,), estimate_imu_bias=True)
    policy.obs_norm.update(torch.randn(256, OBS) * 0.2)
    x = policy.obs_norm(torch.randn(4, OBS) * 0.2)
    with torch.no_grad():
        assert torch.equal(policy.actor_input(x)[:, :OBS], x)  # no correction before it has learned
        policy.estimator[-1].bias[3:] = torch.tensor([0.02, -0.05])
        corrected = policy.actor_input(x)[:, :OBS]
    std = torch.sqrt(policy.obs_norm.var + policy.obs_norm.eps)
    raw, raw_corrected = x * std, corrected * std
    for f in range(OBS // spec.OBS_FRAME):
        roll_pitch = slice(f * spec.OBS_FRAME + spec.SLICE_ROLL_PITCH.start, f * spec.OBS_FRAME + spec.SLICE_ROLL_PITCH.stop)
        assert torch.allclose((raw - raw_corrected)[:, roll_pitch], torch.tensor([0.02, -0.05]).expand(4, 2), atol=1e-6)
    other = torch.ones(OBS, dtype=torch.bool)
    other[policy.attitude_columns] = False
    assert torch.equal(corrected[:, other], x[:, other])


def test_the_correction_removes_no_more_than_the_bound_and_training_sets_the_bias_range(tmp_path):
    torch.manual_seed(0)
    policy = ActorCritic(OBS, CRITIC_OBS, spec.ACTIONS, (16,), (16,), estimator_hidden=(16,), estimate_imu_bias=True)
    policy.obs_norm.update(torch.randn(256, OBS) * 0.2)
    x = policy.obs_norm(torch.randn(4, OBS) * 0.2)
    std = torch.sqrt(policy.obs_norm.var + policy.obs_norm.eps)
    first_roll_pitch = slice(spec.SLICE_ROLL_PITCH.start, spec.SLICE_ROLL_PITCH.stop)
    with torch.no_grad():
        policy.estimator[-1].bias[3:] = torch.tensor([0.02, -0.08])
        policy.imu_error_bound_rad.fill_(0.05)
        removed = ((x - policy.actor_input(x)[:, :OBS]) * std)[:, first_roll_pitch]
        assert torch.allclose(removed, torch.tensor([0.02, -0.05]).expand(4, 2), atol=1e-6)
        policy.imu_error_bound_rad.fill_(0.0)
        assert torch.equal(policy.actor_input(x)[:, :OBS], x)
    out = tmp_path / "run"  # the paper's bias range at r = 0.3: the bound is 0.3 x 0.1 rad, and the checkpoint keeps it
    assert train_main(["--algo", "eco", "--iterations", "1", "--no-curriculum", "--algo.velocity-estimator", "true",
                       "--algo.estimate-imu-bias", "true", "--robust", "--robust-start", "0.3", "--robust-step", "0",
                       "--out", str(out), *SMALL]) == 0
    trained, cfg = load_checkpoint(out / "checkpoint.pt")
    assert float(trained.imu_error_bound_rad) == pytest.approx(0.3 * cfg["env"]["noise"]["euler_bias_rad"])


def test_the_estimator_targets_are_the_true_velocity_and_the_attitude_error():
    obs, critic = torch.zeros(2, OBS), torch.zeros(2, CRITIC_OBS)
    newest, newest_critic = OBS - spec.OBS_FRAME, CRITIC_OBS - spec.CRITIC_FRAME
    rp, vel = spec.SLICE_ROLL_PITCH, spec.CRITIC_SLICE_LIN_VEL
    obs[:, newest + rp.start:newest + rp.stop] = torch.tensor([0.03, 0.07])
    critic[:, newest_critic + rp.start:newest_critic + rp.stop] = torch.tensor([0.01, 0.02])
    critic[:, newest_critic + vel.start:newest_critic + vel.stop] = torch.tensor([0.3, 0.0, 0.1])
    assert torch.allclose(spec.estimator_targets(obs, critic), torch.tensor([0.3, 0.0, 0.1, 0.02, 0.05]).expand(2, 5))


def test_the_mirror_signs_of_the_targets_match_the_mirrored_observation():
    """The targets of a mirrored state (mirrored policy frames, the critic's clean frame mirrored the
    same way and the world's y axis flipped) are ESTIMATOR_TARGET_MIRROR_SIGN times the targets."""
    g = torch.Generator().manual_seed(3)
    obs, critic_obs = torch.randn(64, OBS, generator=g), torch.randn(64, CRITIC_OBS, generator=g)
    mirrored_critic = critic_obs.clone()
    newest = slice(CRITIC_OBS - spec.CRITIC_FRAME, CRITIC_OBS - spec.CRITIC_FRAME + spec.OBS_FRAME)
    mirrored_critic[:, newest] = spec.mirror_obs(critic_obs[:, newest])
    vel = slice(CRITIC_OBS - spec.CRITIC_FRAME + spec.CRITIC_SLICE_LIN_VEL.start,
                CRITIC_OBS - spec.CRITIC_FRAME + spec.CRITIC_SLICE_LIN_VEL.stop)
    mirrored_critic[:, vel] *= torch.tensor([1.0, -1.0, 1.0])  # the lateral velocity flips with the world
    targets = spec.estimator_targets(obs, critic_obs)
    mirrored = spec.estimator_targets(spec.mirror_obs(obs), mirrored_critic)
    torch.testing.assert_close(mirrored, targets * torch.tensor(spec.ESTIMATOR_TARGET_MIRROR_SIGN))
