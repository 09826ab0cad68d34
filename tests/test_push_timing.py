"""The timing scan: one push per start time, the same survival test as the sweep."""

import csv

import pytest

from evaluation import push_timing
from evaluation.cli import UsageError


def test_a_standing_robot_survives_a_tap_and_falls_under_a_shove_at_every_start(tmp_path, capsys):
    out = tmp_path / "scan"
    assert push_timing.main(["--controllers", "stand", "--forces", "2,250", "--direction", "90", "--warmup", "0.5",
                             "--cycle", "0.2", "--starts", "2", "--jobs", "1", "--out", str(out)]) == 0
    rows = list(csv.DictReader(open(out / "timing.csv")))
    assert [(r["force_n"], r["start_s"], r["survived"]) for r in rows] == [
        ("2.0", "0.5", "True"), ("2.0", "0.6", "True"), ("250.0", "0.5", "False"), ("250.0", "0.6", "False")]
    assert "`. .`" in (out / "timing.md").read_text() and "`F F`" in (out / "timing.md").read_text()
    assert "stand       2 N  . ." in capsys.readouterr().out


@pytest.mark.parametrize("flag, value, message", [("--forces", "0", "--forces"), ("--starts", "0", "--starts"),
                                                   ("--duration", "-1", "--duration")])
def test_bad_settings_are_one_line_errors(tmp_path, capsys, flag, value, message):
    assert push_timing.main(["--controllers", "stand", flag, value, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1


def test_start_times_spread_over_one_cycle():
    s = push_timing.TimingSettings(warmup_s=2.0, cycle_s=0.5, starts=5)
    assert s.start_times_s == pytest.approx((2.0, 2.1, 2.2, 2.3, 2.4))
    with pytest.raises(UsageError, match="--cycle"):
        push_timing.TimingSettings(cycle_s=0.0)
