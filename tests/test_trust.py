"""Nothing lost, nothing stale: resume keyed on the whole trial, clear errors for bad input."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from evaluation import compare, push
from evaluation import view

BASE = ["--controllers", "stand", "--speeds", "0.1", "--runs", "2", "--duration", "2", "--warmup", "1", "--jobs", "1"]


def summary(out: Path) -> list[dict]:
    return json.loads((out / "summary.json").read_text())["runs"]


def snapshot(folder: Path) -> dict:
    return {p: p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()} if folder.exists() else {}


def test_rerun_with_other_settings_measures_again_and_reports_them(tmp_path, capsys):
    out = tmp_path / "R"
    assert compare.main([*BASE, "--out", str(out)]) == 0
    first = summary(out)
    capsys.readouterr()
    assert compare.main(["--controllers", "stand", "--speeds", "0.1", "--runs", "2", "--duration", "1.5",
                         "--warmup", "1", "--vy", "0.05", "--seed", "3", "--jobs", "1", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "resuming" not in err and "other settings" in err
    second = summary(out)
    assert len(second) == 2 and {r["seed"] for r in second} == {3, 4}
    assert all(r["trial_key"] not in {f["trial_key"] for f in first} for r in second)
    assert "Episodes of 1.5 s" in (out / "report.md").read_text()
    assert len(list((out / "trials").glob("*.json"))) == 4  # the first request's trials are kept on disk


def test_a_subset_of_controllers_keeps_the_other_controllers_rows(tmp_path):
    out = tmp_path / "R"
    assert compare.main([*BASE, "--controllers", "stand,zero", "--out", str(out)]) == 0
    assert compare.main([*BASE, "--out", str(out)]) == 0
    for name in ("summary.json", "summary.csv", "report.md"):
        assert "zero" in (out / name).read_text(), name
    assert {r["controller"] for r in summary(out)} == {"stand", "zero"}


def test_a_changed_checkpoint_is_a_new_trial(tmp_path):
    from controllers.eco_policy.policy import PolicyController
    from controllers.eco_policy.train import main as train_main

    run = tmp_path / "run"
    assert train_main(["--algo", "ppo", "--iterations", "1", "--num-envs", "16", "--steps-per-env", "4",
                       "--actor-hidden", "8", "--critic-hidden", "8", "--no-progress", "--no-curriculum",
                       "--out", str(run)]) == 0
    before = PolicyController("policy", checkpoint=run / "checkpoint.pt").fingerprint()
    blob = torch.load(run / "checkpoint.pt", weights_only=False)
    blob["policy"]["log_std"] += 0.1
    torch.save(blob, run / "checkpoint.pt")
    assert PolicyController("policy", checkpoint=run / "checkpoint.pt").fingerprint() != before


def test_kill_minus_9_then_rerun_finishes_only_the_missing_trials(tmp_path):
    args = ["--controllers", "stand,zero", "--speeds", "0.0", "--runs", "3", "--duration", "1.5", "--warmup", "0.5",
            "--jobs", "1"]
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert compare.main([*args, "--out", str(whole)]) == 0
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    proc = subprocess.Popen([sys.executable, "-m", "evaluation.compare", *args, "--out", str(cut)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(list((cut / "trials").glob("*.json"))) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    finished = len(list((cut / "trials").glob("*.json")))
    assert 2 <= finished < 6, "the run must be killed part-way"
    rerun = subprocess.run([sys.executable, "-m", "evaluation.compare", *args, "--out", str(cut)], env=env,
                           capture_output=True, text=True)
    assert rerun.returncode == 0, rerun.stderr
    assert f"resuming: {finished} of 6" in rerun.stderr
    strip = lambda rows: [{k: v for k, v in r.items() if k != "diagnostics"} for r in rows]
    assert strip(summary(cut)) == strip(summary(whole))
    assert (cut / "summary.csv").read_text() == (whole / "summary.csv").read_text()


def test_push_sweep_rerun_with_new_directions_measures_them(tmp_path, capsys):
    out = tmp_path / "P"
    import test_push  # noqa: F401  registers tap_test, a controller that lifts each foot once

    common = ["--controllers", "tap_test", "--speed", "0.0", "--durations", "0.1", "--max-force", "8",
              "--resolution", "4", "--warmup", "0.5", "--jobs", "1", "--out", str(out)]
    assert push.main([*common, "--directions", "0.0"]) == 0
    capsys.readouterr()
    assert push.main([*common, "--directions", "22.5,90"]) == 0
    captured = capsys.readouterr()
    assert "resuming" not in captured.err and "other settings" in captured.err
    rows = json.loads((out / "push.json").read_text())["thresholds"]
    assert sorted(r["direction_deg"] for r in rows) == [22.5, 90.0]
    assert all(r["threshold_n"] is not None for r in rows)
    assert "22.5°" in captured.out
    assert push.main([*common, "--directions", "22.5,90"]) == 0
    assert "resuming: 2 of 2" in capsys.readouterr().err


def bad_checkpoint(tmp_path) -> str:
    """A checkpoint whose policy maps 7 actions: not this robot's 10 joints."""
    from controllers.eco_policy.train import main as train_main

    run = tmp_path / "ck"
    assert train_main(["--algo", "ppo", "--iterations", "1", "--num-envs", "16", "--steps-per-env", "4",
                       "--actor-hidden", "8", "--critic-hidden", "8", "--no-progress", "--no-curriculum",
                       "--out", str(run)]) == 0
    blob = torch.load(run / "checkpoint.pt", weights_only=False)
    blob["policy"]["log_std"] = blob["policy"]["log_std"][:7]
    torch.save(blob, run / "checkpoint.pt")
    return str(run / "checkpoint.pt")


CASES = [
    ("compare", ["--out", "/proc/x"], "--out"),
    ("compare", ["--out", "FILE"], "is a file"),
    ("compare", ["--vy", "nan"], "--vy"),
    ("compare", ["--yaw-rate", "inf"], "--yaw-rate"),
    ("compare", ["--speeds", "0.1,inf"], "--speeds"),
    ("compare", ["--duration", "nan"], "--duration"),
    ("compare", ["--controllers", "no_such_module_xyz:Factory"], "cannot load controller"),
    ("compare", ["--controllers", "collections:OrderedDict"], "not a controller"),
    ("push", ["--out", "/proc/x"], "--out"),
    ("push", ["--out", "FILE"], "is a file"),
    ("push", ["--speed", "nan"], "--speed"),
    ("push", ["--max-force", "inf"], "--max-force"),
    ("push", ["--durations", "-0.1"], "--durations"),
    ("push", ["--directions", "400"], "--directions"),
    ("push", ["--directions", "nan"], "--directions"),
    ("push", ["--controllers", "collections:OrderedDict"], "not a controller"),
    ("view", ["--controller", "no_such_module_xyz:Factory"], "cannot load controller"),
    ("view", ["--controller", "collections:OrderedDict"], "not a controller"),
    ("view", ["--duration", "inf"], "--duration"),
]


@pytest.mark.parametrize("tool, argv, message", CASES)
def test_bad_input_gives_one_line_and_changes_nothing(tmp_path, capsys, tool, argv, message):
    existing = tmp_path / "existing"
    existing.mkdir()
    (existing / "summary.json").write_text("[]")
    afile = tmp_path / "a_file"
    afile.write_text("x")
    argv = [str(afile) if a == "FILE" else a for a in argv]
    before = snapshot(tmp_path)
    if tool == "compare":
        rc = compare.main(["--controllers", "stand", "--runs", "1", "--duration", "1", "--warmup", "0.5",
                           "--out", str(existing), *argv])
    elif tool == "push":
        rc = push.main(["--controllers", "stand", "--out", str(existing), *argv])
    else:
        rc = view.main(["--controller", "stand", "--no-live", *argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("tool", ["compare", "push"])
def test_checkpoint_that_does_not_fit_the_robot_is_one_line(tmp_path, capsys, tool):
    ckpt = bad_checkpoint(tmp_path)
    capsys.readouterr()
    from controllers import registry

    with pytest.raises(registry.ControllerError, match="does not fit this robot"):
        registry.resolve("policy", checkpoint=ckpt)
    mod = tmp_path / "badpolicy.py"
    mod.write_text("from controllers.eco_policy.policy import PolicyController\n"
                   f"def Factory():\n    return PolicyController('policy', checkpoint={ckpt!r})\n")
    sys.path.insert(0, str(tmp_path))
    try:
        main = compare.main if tool == "compare" else push.main
        rc = main(["--controllers", "badpolicy:Factory", "--out", str(tmp_path / "o")])
    finally:
        sys.path.remove(str(tmp_path))
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "does not fit this robot" in err and len(err.splitlines()) == 1, err


def test_view_accepts_what_compare_accepts(tmp_path, capsys):
    pytest.importorskip("meshcat")
    html = tmp_path / "run.html"
    rc = view.main(["--controller", "controllers.basic:StandController", "--duration", "0.05", "--record", str(html),
                    "--no-live"])
    assert rc == 0 and html.stat().st_size > 0
    assert "did not fall" in capsys.readouterr().out


def test_the_model_digest_ignores_comments_but_not_physics(tmp_path):
    from evaluation.trials import model_digest
    from sim.robot import MODEL_FILE

    text = MODEL_FILE.read_text()
    commented, changed = tmp_path / "a.xml", tmp_path / "b.xml"
    commented.write_text(text.replace("<mujoco", "<!-- a new note -->\n<mujoco", 1))
    changed.write_text(text.replace('timestep="0.001"', 'timestep="0.002"', 1))
    assert model_digest(commented) == model_digest(MODEL_FILE) != model_digest(changed)
