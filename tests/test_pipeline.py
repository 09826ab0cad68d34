"""The one-command recipe: every phase in one run, each entered by its gate, recorded, resumable."""

import dataclasses
import json
from pathlib import Path

import pytest

from controllers.eco_policy.train import main as train_main
from controllers.eco_policy.training.config import Pipeline, TrainConfig, config_from_dict
from controllers.eco_policy.training.pipeline import PHASES, gate_passed, next_phase_config
from controllers.eco_policy.training.randomization import Randomization
from tests.test_train import TIMING, rows

TINY = ["--num-envs", "16", "--steps-per-env", "8", "--actor-hidden", "32", "32", "--critic-hidden", "32", "32",
        "--threads", "1", "--no-progress", "--fade-step", "0.5", "--gate-fall-s", "0", "--gate-contact=-1",
        "--gate-speed-ratio=-1e9", "--robust-gate-fall-s", "0", "--robust-gate-speed-ratio=-1e9",
        "--pipeline.walk-hold-iterations", "1", "--pipeline.min-time-between-falls-s", "0",
        "--pipeline.track-min-iterations", "1", "--pipeline.track-max-iterations", "2", "--pipeline.walker-num-envs", "8",
        "--pipeline.walker-steps-per-env", "10", "--pipeline.robust-step", "0.5", "--pipeline.energy-ramp-iterations", "4",
        "--pipeline.energy-max-iterations", "5", "--pipeline.energy-tolerance", "1e9",
        "--pipeline.settle-iterations", "3"]


def phases(run):
    return [(e["phase"], e["iteration"]) for e in json.loads((run / "phases.json").read_text()) if "phase" in e]


def test_the_default_recipe_runs_every_phase_records_them_and_resumes_across_them(tmp_path):
    full, part = tmp_path / "full", tmp_path / "part"
    assert train_main(["--algo", "eco", "--iterations", "16", "--out", str(full), *TINY]) == 0
    assert [p for p, _ in phases(full)] == list(PHASES)
    cfg = json.loads((full / "config.json").read_text())
    assert cfg["recipe"] == "pipeline" and cfg["algo"]["multiplier_rule"] == "pid"
    robust_cfg = json.loads((full / "snapshots" / f"robust-it{dict(phases(full))['robust']:05d}" / "config.json").read_text())
    start_w, end_w, first, last = robust_cfg["energy_limit_schedule"]
    assert end_w == pytest.approx(Pipeline.energy_threshold_j / 24.0) and start_w >= end_w and last - first == 4
    assert cfg["algo"]["lambda_max"] == Pipeline.lambda_max
    slope = Pipeline.terrain_slope_deg / Pipeline.robust_max_scale  # +-terrain_slope_deg once r reaches its ceiling
    assert cfg["env"]["randomization"]["slope_deg"] == cfg["env"]["randomization"]["side_slope_deg"] == [-slope, slope]
    a = rows(full / "progress.csv")
    energy_start, robust_start = dict(phases(full))["energy"], dict(phases(full))["robust"]
    assert 4 <= robust_start - energy_start <= 5  # not before the threshold's ramp is over, at most its max
    r = [float(x["robust_scale"]) for x in a]
    assert all(v != v for v in r[:robust_start])  # nominal physics until the robust phase
    assert r[robust_start:] == [0.0] + [0.5] * (15 - robust_start)  # ramped to its ceiling, then held
    # the energy constraint stays in force while the robustness ramps up
    settle_start = dict(phases(full))["settle"]
    assert settle_start == 16 - 3  # the run's last settle_iterations
    limits = [float(x["energy_limit_w"]) for x in a]
    assert limits[robust_start:settle_start] == pytest.approx([end_w] * (settle_start - robust_start))
    # settle: the action std bounded, the threshold stepping on down by the hold rule, the robustness as it was
    assert cfg["algo"]["max_std"] == Pipeline.settle_max_std
    assert all(float(x["action_std"]) <= Pipeline.settle_max_std + 1e-6 for x in a[settle_start:])
    settle_w = Pipeline.settle_energy_threshold_j / 24.0
    assert end_w > limits[-1] >= settle_w - 1e-9
    assert all(b <= a + 1e-9 for a, b in zip(limits[settle_start:], limits[settle_start + 1:]))
    assert cfg["energy_limit_schedule"][:2] == pytest.approx([end_w, settle_w])
    assert cfg["robust_ramp"]["perturbation_max_scale"] == Pipeline.settle_perturbation_max_scale
    pert = [float(x["perturbation_scale"]) for x in a]
    assert max(pert[robust_start:]) <= max(Pipeline.perturbation_max_scale, Pipeline.settle_perturbation_max_scale)
    # stopped in the middle of a phase, resumed in a later call: the same run
    assert train_main(["--algo", "eco", "--iterations", "6", "--out", str(part), *TINY]) == 0
    assert train_main(["--resume", str(part), "--iterations", "16", "--no-progress"]) == 0
    assert phases(part) == phases(full)
    b = rows(part / "progress.csv")
    for key in ("reward_per_step", "energy_cost_w", "robust_scale", "energy_limit_w", "lambda_energy"):
        assert [float(r[key]) for r in a] == pytest.approx([float(r[key]) for r in b], rel=1e-5, nan_ok=True), key
    assert set(a[0]) - TIMING == set(b[0]) - TIMING


def test_hand_made_phases_are_single_runs_and_a_pipeline_refuses_phase_flags(tmp_path, capsys):
    assert train_main(["--algo", "ppo", "--iterations", "1", "--no-curriculum", "--out", str(tmp_path / "one"),
                       *TINY]) == 0
    assert json.loads((tmp_path / "one" / "config.json").read_text())["recipe"] == "single"
    assert train_main(["--recipe", "pipeline", "--robust", "--out", str(tmp_path / "bad"), *TINY]) == 2
    assert "--robust configures one phase by hand" in capsys.readouterr().err


def test_gates_of_the_phases():
    p = Pipeline(walk_hold_iterations=2, min_time_between_falls_s=20.0, track_min_iterations=2, energy_ramp_iterations=2)
    row = lambda **kw: {"curriculum_weight": 0.0, "fall_rate": 0.0, "speed_ratio": 1.0, "robust_scale": 0.5,
                        "energy_cost_w": 3.9, "energy_limit_w": 3.75, **kw}
    assert not gate_passed("walk", [row(curriculum_weight=0.1), row()], p, 0.01)
    assert gate_passed("walk", [row(curriculum_weight=0.1), row(), row()], p, 0.01)
    assert not gate_passed("walk", [row(), row(fall_rate=0.01)], p, 0.01)  # a fall per second on average
    assert not gate_passed("track", [row(), row(speed_ratio=1.5)], p, 0.01)
    assert gate_passed("track", [row(speed_ratio=1.05), row(speed_ratio=0.97)], p, 0.01)
    assert not gate_passed("energy", [row()], p, 0.01, final_limit_w=3.75)  # fewer iterations than the ramp's
    assert gate_passed("energy", [row(), row()], p, 0.01, final_limit_w=3.75)  # within 10 % of the threshold
    assert not gate_passed("energy", [row(), row(energy_limit_w=4.0)], p, 0.01, final_limit_w=3.75)  # held back
    assert not gate_passed("energy", [row(), row(energy_cost_w=4.5)], p, 0.01, final_limit_w=3.75)
    assert gate_passed("energy", [row(), row(energy_cost_w=9.0)], p, 0.01, constrained=False)  # PPO: the ramp's length
    assert not gate_passed("robust", [row()] * 100, p, 0.01)  # the last phase runs to the end
    with pytest.raises(ValueError, match="final_limit_w"):
        gate_passed("energy", [row(), row()], p, 0.01)


def test_the_default_command_smoke_runs(tmp_path):
    """The README's command from a fresh clone, five iterations."""
    assert train_main(["--algo", "eco", "--iterations", "5", "--threads", "1", "--no-progress",
                       "--out", str(tmp_path / "smoke")]) == 0
    assert phases(tmp_path / "smoke") == [("walk", 0)]


def test_the_energy_model_is_fixed_at_resume(tmp_path, capsys):
    run = tmp_path / "run"
    assert train_main(["--algo", "eco", "--iterations", "1", "--energy-model", "electrical", "--out", str(run), *TINY]) == 0
    assert json.loads((run / "config.json").read_text())["env"]["energy_model"] == "electrical"
    assert train_main(["--resume", str(run), "--iterations", "2", "--energy-model", "mechanical", "--no-progress"]) == 2
    assert "fixed at --resume" in capsys.readouterr().err
    assert train_main(["--resume", str(run), "--iterations", "2", "--no-progress"]) == 0


def test_the_threshold_steps_down_only_while_the_energy_follows_it():
    linear = TrainConfig(energy_limit_schedule=(20.0, 4.0, 100, 116))
    assert [linear.next_limit_w(i, 5.0, [(99.0, 0.5)]) for i in (90, 100, 108, 116, 200)] == [20.0, 20.0, 12.0, 4.0, 4.0]
    held = TrainConfig(energy_limit_schedule=(20.0, 4.0, 100, 116), energy_limit_hold_tolerance=0.1)
    dt = held.env.policy_dt_s
    steady = dt / held.pipeline.min_time_between_falls_s / 2  # a fall every 40 s per robot
    assert held.next_limit_w(100, 33.0, [(40.0, 0.0)]) == 20.0  # the phase starts at the gait's energy
    assert held.next_limit_w(101, 20.0, [(20.8, steady), (23.0, steady)]) == 19.0  # within 10 %: one step
    assert held.next_limit_w(101, 20.0, [(22.1, steady)]) == 20.0  # lagging: held
    assert held.next_limit_w(101, 20.0, [(15.0, 4 * steady)]) == 20.0  # a fall every 10 s: held
    assert held.next_limit_w(300, 4.5, [(3.0, 0.0)]) == 4.0  # never past the end
    released = dataclasses.replace(held, energy_limit_release_on_falls=True)
    assert released.next_limit_w(101, 5.0, [(6.0, 4 * steady)]) == 6.0  # falling: up to the energy
    assert released.next_limit_w(101, 5.0, [(40.0, 4 * steady)]) == 20.0  # never above the schedule's start
    assert released.next_limit_w(101, 5.0, [(5.2, steady)]) == 4.0  # steady: the hold rule's step
    rising = TrainConfig(energy_limit_schedule=(4.0, 20.0, 0, 16), energy_limit_hold_tolerance=0.1)
    assert rising.next_limit_w(1, 4.0, [(3.0, 0.0)]) == 5.0 and rising.next_limit_w(1, 19.5, [(3.0, 0.0)]) == 20.0
    with pytest.raises(ValueError, match="energy_limit_hold_tolerance"):
        TrainConfig(energy_limit_hold_tolerance=-1.0)
    with pytest.raises(ValueError, match="could never pass"):
        Pipeline(energy_ramp_iterations=10, energy_max_iterations=5)


def test_a_lagging_energy_holds_the_threshold_and_the_run_resumes_exactly_and_from_a_phase_start(tmp_path):
    """The hold rule in a run (tiny policies lag far behind any threshold), its memory across a
    resume, and the exact state kept at each phase start."""
    lagging = [*TINY[:-2], "--pipeline.energy-tolerance", "0.01", "--pipeline.energy-max-iterations", "6"]
    full, part = tmp_path / "full", tmp_path / "part"
    assert train_main(["--algo", "eco", "--iterations", "12", "--out", str(full), *lagging]) == 0
    a = rows(full / "progress.csv")
    energy_start = dict(phases(full))["energy"]
    limits = [float(x["energy_limit_w"]) for x in a[energy_start:energy_start + 6]]
    start_w, end_w, _, _ = json.loads((full / "config.json").read_text())["energy_limit_schedule"]
    assert limits[0] == pytest.approx(start_w) and min(limits) > end_w  # held short of the end
    assert json.loads((full / "phases.json").read_text())[-1]["reason"] == "max iterations"
    assert train_main(["--algo", "eco", "--iterations", str(energy_start + 3), "--out", str(part), *lagging]) == 0
    assert train_main(["--resume", str(part), "--iterations", "12", "--no-progress"]) == 0
    b = rows(part / "progress.csv")
    assert [float(x["energy_limit_w"]) for x in b] == pytest.approx([float(x["energy_limit_w"]) for x in a])
    kept = full / "snapshots" / f"energy-it{energy_start:05d}"
    assert {p.name for p in kept.iterdir()} == {"resume.pt", "checkpoint.pt", "config.json", "phases.json", "progress.csv"}
    branch = tmp_path / "branch"
    branch.mkdir()
    for p in kept.iterdir():
        (branch / p.name).write_bytes(p.read_bytes())
    assert train_main(["--resume", str(branch), "--iterations", str(energy_start + 2), "--no-progress"]) == 0
    c = rows(branch / "progress.csv")
    assert [float(x["reward_per_step"]) for x in c] == pytest.approx(
        [float(x["reward_per_step"]) for x in a[:energy_start + 2]], rel=1e-5)


def test_every_committed_training_config_loads():
    """Old runs keep loading after fields are retired (fine-tuning, --resume and the cards read them)."""
    root = Path(__file__).resolve().parents[1]
    configs = [p for d in ("controllers/eco_policy/checkpoints", "training_runs") for p in (root / d).rglob("config.json")]
    loaded = [config_from_dict(d) for d in (json.loads(p.read_text()) for p in configs) if "env" in d]  # not imitation
    assert len(loaded) >= 10


def test_settle_may_ramp_the_pushes_past_the_robust_phase_under_a_speed_ceiling():
    cfg = TrainConfig(pipeline=Pipeline(settle_perturbation_max_scale=2.5, settle_max_speed_ratio=1.1))
    robust = next_phase_config(cfg, "robust", [])
    settle = next_phase_config(robust, "settle", [{"iteration": 10}])
    assert robust.robust_ramp.perturbation_max_scale == Pipeline.perturbation_max_scale
    assert robust.robust_ramp.max_speed_ratio == float("inf")
    assert (settle.robust_ramp.perturbation_max_scale, settle.robust_ramp.max_speed_ratio) == (2.5, 1.1)
    assert settle.robust_ramp.max_scale == robust.robust_ramp.max_scale  # r itself stays where robust left it
    # the robust phase's own ramp past the paper's and its own ceiling stay in force
    own = dataclasses.replace(robust, robust_ramp=dataclasses.replace(robust.robust_ramp, perturbation_max_scale=3.0,
                                                                      max_speed_ratio=1.05))
    settled = next_phase_config(own, "settle", [{"iteration": 10}])
    assert (settled.robust_ramp.perturbation_max_scale, settled.robust_ramp.max_speed_ratio) == (3.0, 1.05)
    with pytest.raises(ValueError, match="settle_perturbation_max_scale"):
        Pipeline(settle_perturbation_max_scale=0.5)


def test_settle_may_shrink_the_steps_over_its_second_half():
    cfg = TrainConfig(iterations=1000, pipeline=Pipeline(settle_iterations=300, settle_final_desired_kl=0.001))
    settle = next_phase_config(next_phase_config(cfg, "robust", []), "settle", [{"iteration": 700}])
    assert settle.desired_kl_schedule == (cfg.algo.desired_kl, 0.001, 850, 1000)
    assert settle.desired_kl_at(700) == settle.desired_kl_at(850) == cfg.algo.desired_kl
    assert settle.desired_kl_at(925) == pytest.approx(cfg.algo.desired_kl * 0.1 ** 0.5)  # geometric
    assert settle.desired_kl_at(1000) == pytest.approx(0.001)
    plain = next_phase_config(next_phase_config(TrainConfig(), "robust", []), "settle", [{"iteration": 700}])
    assert plain.desired_kl_schedule == () and plain.desired_kl_at(1999) == plain.algo.desired_kl
    with pytest.raises(ValueError, match="settle_final_desired_kl"):
        Pipeline(settle_final_desired_kl=-1.0)
    with pytest.raises(ValueError, match="desired_kl_schedule"):
        TrainConfig(desired_kl_schedule=(0.01, 0.0, 0, 10))


def test_settle_may_widen_the_payload_and_motor_strength_ranges():
    cfg = TrainConfig(pipeline=Pipeline(settle_payload_kg=(-1.0, 2.0), settle_motor_strength=(0.6, 1.2)))
    robust = next_phase_config(cfg, "robust", [])
    settle = next_phase_config(robust, "settle", [{"iteration": 10}])
    assert robust.env.randomization.payload_kg == Randomization.payload_kg  # the robust phase keeps the paper's
    assert (settle.env.randomization.payload_kg, settle.env.randomization.motor_strength) == ((-1.0, 2.0), (0.6, 1.2))
    assert settle.env.randomization.floor_friction == robust.env.randomization.floor_friction
    plain = next_phase_config(next_phase_config(TrainConfig(), "robust", []), "settle", [{"iteration": 10}])
    assert plain.env.randomization == robust.env.randomization
    for bad in (dict(settle_payload_kg=(1.0, -1.0)), dict(settle_motor_strength=(0.0, 1.2))):
        with pytest.raises(ValueError, match="settle_"):
            Pipeline(**bad)
