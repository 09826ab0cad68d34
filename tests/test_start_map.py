"""The start map: starts from standing under a steady force, in the training environment."""

import numpy as np

from controllers.eco_policy.store import from_repo
from controllers.eco_policy.training.start_map import format_map, main, start_map

ECO = from_repo("controllers/eco_policy/checkpoints/eco/v0.60/checkpoint.pt")


def test_the_committed_eco_stands_without_a_force_and_falls_to_a_strong_headwind():
    fell_s = start_map(ECO, forces_n=(0.0, -6.0), drifts_mps=(0.0,), duration_s=2.0)
    assert fell_s.shape == (2, 1)
    assert np.isnan(fell_s[0, 0])  # no force: it walks off
    assert 0.2 < fell_s[1, 0] < 2.0  # a 6 N headwind: it falls within the start
    assert "." in format_map(fell_s, (0.0, -6.0), (0.0,))


def test_a_missing_checkpoint_is_a_one_line_error(tmp_path, capsys):
    assert main([str(tmp_path / "nope.pt")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "not found" in err and "\n" not in err
