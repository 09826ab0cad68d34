import json

import pytest

from evaluation import compare

FIELDS = {"controller", "speed_cmd_mps", "run", "seed", "fell", "duration_s", "speed_mean_mps", "speed_error_mps",
          "power_mean_w", "energy_j", "body_height_mean_m", "body_height_std_m", "cost_of_transport"}


def test_compare_stand_and_zero(tmp_path, capsys):
    out = tmp_path / "cmp"
    rc = compare.main(["--controllers", "stand,zero", "--speeds", "0.0", "--runs", "2", "--duration", "3",
                       "--warmup", "1", "--seed", "0", "--out", str(out), "--jobs", "2"])
    assert rc == 0
    records = json.loads((out / "summary.json").read_text())
    assert len(records) == 4 and all(FIELDS <= set(r) for r in records)
    by = {(r["controller"], r["run"]): r for r in records}
    assert not by["stand", 0]["fell"] and by["zero", 0]["fell"]
    assert by["stand", 1]["seed"] == 1
    assert (out / "summary.csv").read_text().startswith("controller,speed_cmd_mps,run,seed,fell")
    assert (out / "report.md").exists()
    assert "stand" in capsys.readouterr().out

    # a second call with the same --out resumes: nothing is re-run
    rc = compare.main(["--controllers", "stand,zero", "--speeds", "0.0", "--runs", "2", "--duration", "3",
                       "--warmup", "1", "--out", str(out)])
    assert rc == 0 and "resuming: 4 of 4" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["--controllers", "nope"], "unknown controller 'nope'"),
    (["--controllers", "stand", "--duration", "-2"], "--duration must be a positive"),
    (["--controllers", "stand", "--out", "/no/such/parent/out"], "create it first"),
    (["--controllers", "stand", "--speeds", "fast"], "--speeds must be comma-separated numbers"),
])
def test_bad_input_gives_one_line_error(argv, message, capsys):
    assert compare.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_compare_writes_a_clip_per_controller_into_the_report(tmp_path):
    out = tmp_path / "clips"
    assert compare.main(["--controllers", "stand", "--speeds", "0.0", "--runs", "1", "--duration", "1.0", "--warmup", "0.5",
                 "--jobs", "1", "--videos", "--out", str(out)]) == 0
    assert (out / "video_stand.gif").stat().st_size > 0
    assert "video_stand.gif" in (out / "report.md").read_text()
    assert (out / "speed_tracking.png").exists()
