"""The swing profile: foot heights over the gait clock, in the training environment."""

import pytest

from controllers.eco_policy.store import from_repo
from controllers.eco_policy.training.swing_profile import format_profile, main, swing_profile

ECO = from_repo("controllers/eco_policy/checkpoints/eco/v0.60/checkpoint.pt")
PPO = from_repo("controllers/eco_policy/checkpoints/ppo/v0.60/checkpoint.pt")


def test_ppo_steps_higher_than_eco_and_each_foot_swings_on_its_half_of_the_clock():
    (eco, eco_term, eco_fell), (ppo, ppo_term, ppo_fell) = (swing_profile(c, duration_s=4.0) for c in (ECO, PPO))
    assert eco_fell == ppo_fell == 0
    assert ppo[:, 0].max() > 0.012 and ppo[:, 1].max() > 0.012  # ppo's swing: 2-3 cm on the clock
    assert ppo_term > 2.0 * eco_term > 0.0  # the lean gait: a few mm
    right_half, left_half = slice(0, 4), slice(4, 8)
    assert ppo[right_half, 0].max() > ppo[left_half, 0].max() and ppo[left_half, 1].max() > ppo[right_half, 1].max()
    assert "peak" in format_profile(ppo)


def test_bad_arguments_and_a_missing_checkpoint_are_one_line_errors(tmp_path, capsys):
    assert main([str(tmp_path / "nope.pt")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "not found" in err and "\n" not in err
    with pytest.raises(SystemExit) as exc:
        main([str(ECO), "--settle-s", "7"])  # beyond the walk's 6 s
    assert exc.value.code == 2
