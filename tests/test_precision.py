"""bf16 update (``--algo.precision bf16``): it learns what fp32 learns.

The fp32 update keeps its parameter-equivalence test (test_update.py). bf16 rounds every
activation to 8 bits of mantissa, so its parameters cannot match to 1e-5; instead it must reach
the same constrained optimum with the same multiplier, move the parameters the same way in one
update, and follow the same training curve within a stated band."""

import copy
import csv

import pytest
import torch

from controllers.eco_policy import spec
from controllers.eco_policy.train import main as train_main
from controllers.eco_policy.training.algorithms import AlgoConfig, ConstrainedPPO
from tests.test_cmdp import mean_tail, solve
from tests.test_update import policy_and_batch

SMALL = ["--num-envs", "64", "--steps-per-env", "24", "--actor-hidden", "32", "32", "--critic-hidden", "32", "32",
         "--no-progress", "--threads", "1"]


def test_bf16_reaches_the_cmdp_optimum_and_multiplier_of_fp32():
    fp32, hist32 = solve("eco", iterations=600)
    bf16, hist16 = solve("eco", iterations=600, precision="bf16")
    assert mean_tail(hist16) == pytest.approx(1.0, abs=0.08)  # the constrained optimum mu* = 1
    assert float(bf16.lambdas[0].detach()) == pytest.approx(2.0, abs=0.35)  # lambda* = 2
    assert mean_tail(hist16) == pytest.approx(mean_tail(hist32), abs=0.03)
    assert float(bf16.lambdas[0].detach()) == pytest.approx(float(fp32.lambdas[0].detach()), abs=0.15)
    reward = lambda mu: -((mu - 2.0) ** 2 + 0.3 ** 2)  # E[-(a - 2)^2] for a ~ N(mu, 0.3^2)
    assert reward(mean_tail(hist16)) == pytest.approx(reward(mean_tail(hist32)), abs=0.05)


def test_one_bf16_update_moves_the_parameters_as_fp32_does():
    policy, batch = policy_and_batch(4096)
    before = torch.nn.utils.parameters_to_vector(policy.parameters()).detach().clone()
    moved = {}
    for precision in ("fp32", "bf16"):
        learner = ConstrainedPPO(copy.deepcopy(policy), AlgoConfig(algo="eco", lambda_init=0.3, precision=precision),
                                 spec.mirror_obs, spec.mirror_action)
        learner.update(batch, 6.0, 0.2, generator=torch.Generator().manual_seed(1))
        moved[precision] = torch.nn.utils.parameters_to_vector(learner.policy.parameters()).detach() - before
        assert all(p.dtype == torch.float32 for p in learner.policy.parameters())  # fp32 master weights
    cosine = torch.nn.functional.cosine_similarity(moved["fp32"], moved["bf16"], dim=0)
    assert cosine > 0.97
    assert moved["bf16"].norm() == pytest.approx(float(moved["fp32"].norm()), rel=0.05)


@pytest.fixture
def torch_threads():
    """The trainer sets torch's thread count for the process: give the next tests theirs back."""
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def test_a_short_bf16_training_run_follows_the_fp32_curve(tmp_path, torch_threads):
    """Same seed, 12 iterations of 64 robots: at every iteration the reward per step stays within
    4 % of fp32's, the energy cost within 8 % and the action std within 1 % (measured: 2.0 %,
    3.3 %, 0.5 %; fp32 with seeds 3 and 4 differed by 5.1 %, 17.8 % and 0.9 %)."""
    curves = {}
    for precision in ("fp32", "bf16"):
        out = tmp_path / precision
        assert train_main(["--algo", "eco", "--iterations", "12", "--seed", "3", "--out", str(out),
                           "--algo.precision", precision, *SMALL]) == 0
        with open(out / "progress.csv") as fh:
            curves[precision] = list(csv.DictReader(fh))
    for a, b in zip(curves["fp32"], curves["bf16"]):
        assert float(b["reward_per_step"]) == pytest.approx(float(a["reward_per_step"]), rel=0.04)
        assert float(b["energy_cost_w"]) == pytest.approx(float(a["energy_cost_w"]), rel=0.08)
        assert float(b["action_std"]) == pytest.approx(float(a["action_std"]), rel=0.01)


def test_an_unknown_precision_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown precision 'fp16'; choose from fp32, bf16"):
        AlgoConfig(precision="fp16")
