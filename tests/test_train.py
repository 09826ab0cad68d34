import csv
import json

import numpy as np
import pytest
import torch

from controllers.eco_policy.training.algorithms import ALGORITHMS
from controllers.eco_policy.policy import CheckpointError, PolicyController, export, load_checkpoint
from controllers.eco_policy.train import main as train_main
from controllers.eco_policy.training.config import config_from_dict
from controllers.eco_policy.training.trainer import Trainer
from sim.harness import EpisodeConfig, VelocityCommand, run_episode

SMALL = ["--num-envs", "64", "--steps-per-env", "8", "--actor-hidden", "32", "32", "--critic-hidden", "32", "32",
         "--no-progress"]
TIMING = {"wall_s", "steps_per_s", "time_physics_s", "time_env_s", "time_inference_s", "time_update_s"}


def rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_two_iterations_of_every_algorithm(tmp_path, algo):
    out = tmp_path / algo
    assert train_main(["--algo", algo, "--iterations", "2", "--out", str(out), *SMALL]) == 0
    log = rows(out / "progress.csv")
    assert [r["iteration"] for r in log] == ["1", "2"]
    assert [int(r["env_steps"]) for r in log] == [64 * 8, 2 * 64 * 8]  # --num-envs x --steps-per-env per iteration
    assert all(0.0 < float(r["energy_cost_w"]) < 200.0 for r in log)  # motors do work, below 10 joints x 10.5 Nm x 2 rad/s
    assert 0.0 <= float(log[0]["reward/tracking_lin_vel"]) <= 1.0
    assert float(log[0]["action_std"]) == pytest.approx(0.5, rel=0.05)  # the configured initial std
    policy, cfg = load_checkpoint(out / "checkpoint.pt")
    assert cfg["algo"]["algo"] == algo
    assert (out / "tb").is_dir()


def test_resume_reproduces_the_uninterrupted_run(tmp_path):
    full, part = tmp_path / "full", tmp_path / "part"
    assert train_main(["--algo", "eco", "--iterations", "3", "--seed", "5", "--out", str(full), *SMALL]) == 0
    assert train_main(["--algo", "eco", "--iterations", "2", "--seed", "5", "--out", str(part), *SMALL]) == 0
    assert train_main(["--resume", str(part), "--iterations", "3", "--no-progress"]) == 0
    a, b = rows(full / "progress.csv"), rows(part / "progress.csv")
    assert len(a) == len(b) == 3
    for key in a[2]:
        if key not in TIMING:
            assert float(a[2][key]) == pytest.approx(float(b[2][key]), rel=1e-6, abs=1e-9, nan_ok=True), key
    pa = torch.load(full / "checkpoint.pt", weights_only=False)["policy"]
    pb = torch.load(part / "checkpoint.pt", weights_only=False)["policy"]
    assert all(torch.allclose(pa[k], pb[k], atol=1e-6) for k in pa)


def test_policy_controller_runs_in_the_harness_and_exports(tmp_path):
    out = tmp_path / "run"
    assert train_main(["--algo", "ppo", "--iterations", "1", "--no-curriculum", "--out", str(out), *SMALL]) == 0
    controller = PolicyController("ppo", checkpoint=out / "checkpoint.pt")
    result = run_episode(controller, EpisodeConfig(duration_s=0.5, command=VelocityCommand.constant(0.1)))
    assert len(result.record.t) > 0 and not result.failed

    paths = export(out / "checkpoint.pt", tmp_path / "export")
    scripted = torch.jit.load(str(paths["torchscript"]))
    policy, _ = load_checkpoint(out / "checkpoint.pt")
    obs = torch.randn(3, 15 * 40)
    from controllers.eco_policy.spec import ACTION_SCALE
    from sim.robot import NOMINAL_LEG_Q

    expected = torch.as_tensor(NOMINAL_LEG_Q, dtype=torch.float32) + ACTION_SCALE * policy.action_mean(obs).clamp(-18, 18)
    assert torch.allclose(scripted(obs), expected.detach(), atol=1e-5)
    assert paths["onnx"].stat().st_size > 0 and paths["spec"].exists()


def test_missing_and_corrupt_checkpoints_give_clear_errors(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(bad)
    torch.save({"something": 1}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not a bruce-eco-policy"):
        load_checkpoint(tmp_path / "foreign.pt")


def test_resume_with_another_reward_set_widens_the_log(tmp_path):
    import json

    out = tmp_path / "run"
    assert train_main(["--algo", "ppo", "--iterations", "2", "--reward-set", "paper", "--out", str(out), *SMALL]) == 0
    cfg = json.loads((out / "config.json").read_text())
    cfg["env"]["reward_set"] = "authors"
    (out / "config.json").write_text(json.dumps(cfg))
    assert train_main(["--resume", str(out), "--iterations", "3", "--no-progress"]) == 0
    log = rows(out / "progress.csv")
    assert [r["iteration"] for r in log] == ["1", "2", "3"]
    assert log[0]["reward/low_speed"] == "" and log[2]["reward/low_speed"] != ""
    assert 0.0 <= float(log[2]["reward/tracking_lin_vel"]) <= 1.0


def test_resume_can_start_the_robust_phase_and_records_it(tmp_path):
    import json

    out = tmp_path / "run"
    assert train_main(["--algo", "ppo", "--iterations", "1", "--recipe", "single", "--out", str(out), *SMALL]) == 0
    assert json.loads((out / "config.json").read_text())["env"]["randomization"]["payload_kg"] is None
    assert train_main(["--resume", str(out), "--iterations", "2", "--robust", "--speed-range", "0.1,0.2",
                       "--no-progress"]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["env"]["randomization"]["payload_kg"] == [-0.5, 0.5] and cfg["env"]["command_vx_mps"] == [0.1, 0.2]
    phases = json.loads((out / "phases.json").read_text())
    assert phases == [{"iteration": 1, "env_steps": 512, "wall_s": phases[0]["wall_s"], "robust": True,
                       "robust_ramp": cfg["robust_ramp"], "command_vx_mps": [0.1, 0.2]}]
    assert cfg["robust_ramp"]["start_scale"] == 0.0  # ramped, not all at once
    assert float(rows(out / "progress.csv")[1]["robust_scale"]) == 0.0
    assert [r["iteration"] for r in rows(out / "progress.csv")] == ["1", "2"]


def guarded_run(tmp_path, flags, column):
    """Train 3 iterations in one go and 2 + 1 resumed; check that the resumed run logs the same ``column`` and
    reward, and return the full run's log, its ``column`` and a trainer resumed from its end."""
    full, part = tmp_path / "full", tmp_path / "part"
    assert train_main([*flags, "--iterations", "3", "--out", str(full)]) == 0
    assert train_main([*flags, "--iterations", "2", "--out", str(part)]) == 0
    assert train_main(["--resume", str(part), "--iterations", "3", "--no-progress"]) == 0
    log = rows(full / "progress.csv")
    guard = [float(r[column]) for r in log]
    assert [float(r[column]) for r in rows(part / "progress.csv")] == pytest.approx(guard, rel=1e-6)
    assert float(rows(part / "progress.csv")[2]["reward_per_step"]) == pytest.approx(float(log[2]["reward_per_step"]), rel=1e-6)
    return log, guard, Trainer(config_from_dict(json.loads((full / "config.json").read_text())), full, resume=True)


def test_the_speed_guard_weighs_the_speed_term_up_while_too_fast_and_resumes(tmp_path):
    guarded = ["--algo", "eco", "--seed", "3", "--recipe", "single", "--robust", "--no-curriculum",
               "--reward-scale", "tracking_mean_vel=6", "--robust-gate-max-speed-ratio", "-1",
               "--robust-ramp.speed-guard-gain", "0.5", "--robust-ramp.speed-guard-max", "100", *SMALL]
    log, guard, trainer = guarded_run(tmp_path, guarded, "speed_guard")
    assert guard[0] == 0.0  # the first iteration trains at the configured scale
    for i in (1, 2):  # then g grows by gain x (speed ratio - ceiling) of the iteration before
        assert guard[i] == pytest.approx(guard[i - 1] + 0.5 * (float(log[i - 1]["speed_ratio"]) + 1.0), rel=1e-6)
    g = trainer.speed_guard
    assert g == pytest.approx(guard[2] + 0.5 * (float(log[2]["speed_ratio"]) + 1.0), rel=1e-6)
    trainer.step()
    assert trainer.env.scales["tracking_mean_vel"] == pytest.approx(6.0 * (1.0 + g))
    trainer.env.close()


def test_the_swing_floor_weighs_the_swing_term_up_while_below_its_floor_and_resumes(tmp_path):
    floored = ["--algo", "eco", "--seed", "4", "--no-curriculum", "--reward-scale", "swing_height=6",
               "--swing-floor", "1.0", "--swing-floor-gain", "0.5", *SMALL]  # a floor above the term's reach: g grows
    log, guard, trainer = guarded_run(tmp_path, floored, "swing_guard")
    assert guard[0] == 0.0
    for i in (1, 2):  # g grows by gain x (1 - term / floor) of the iteration before
        assert guard[i] == pytest.approx(guard[i - 1] + 0.5 * (1.0 - float(log[i - 1]["reward/swing_height"])), rel=1e-6)
    g = trainer.swing_guard
    assert g == pytest.approx(guard[2] + 0.5 * (1.0 - float(log[2]["reward/swing_height"])), rel=1e-6)
    trainer.step()
    assert trainer.env.scales["swing_height"] == pytest.approx(6.0 * (1.0 + g))
    trainer.env.close()
    config = json.loads((tmp_path / "full" / "config.json").read_text())
    with pytest.raises(ValueError, match="swing_floor needs a swing_height scale"):
        config_from_dict({**config, "env": {**config["env"], "reward_scales_override": []}})


def test_init_from_starts_the_actor_warms_the_critic_and_checks_the_spec(tmp_path, capsys):
    start = tmp_path / "start"
    assert train_main(["--algo", "ppo", "--iterations", "1", "--no-curriculum", "--out", str(start), *SMALL]) == 0
    out = tmp_path / "energy"
    assert train_main(["--algo", "eco", "--iterations", "3", "--init-from", str(start / "checkpoint.pt"),
                       "--critic-warmup", "1", "--bc-weight", "1.0", "--bc-until", "2", "--init-std", "0.1",
                       "--energy-schedule", "240,60,1,3", "--out", str(out), *SMALL]) == 0
    log = rows(out / "progress.csv")
    assert [float(r["actor_frozen"]) for r in log] == [1.0, 0.0, 0.0]
    lr = [float(r["learning_rate"]) for r in log]
    assert lr[0] == 1e-3 and lr[1] < 1e-3  # the started actor learns from a small rate upwards, fresh moments
    assert [float(r["bc_weight"]) for r in log] == pytest.approx([1.0, 0.5, 0.0])
    assert [float(r["energy_limit_w"]) for r in log] == pytest.approx([10.0, 10.0, 6.25])
    assert [float(r["curriculum_weight"]) for r in log] == [0.0, 0.0, 0.0]  # no training wheels for a walker
    assert float(log[0]["action_std"]) == pytest.approx(0.1, rel=1e-4)
    # a fixed threshold at --resume ends the schedule
    assert train_main(["--resume", str(out), "--iterations", "4", "--energy-threshold", "48", "--no-progress"]) == 0
    assert float(rows(out / "progress.csv")[-1]["energy_limit_w"]) == pytest.approx(2.0)
    begin = torch.load(start / "checkpoint.pt", weights_only=False)["policy"]
    end = torch.load(out / "checkpoint.pt", weights_only=False)["policy"]
    assert torch.equal(begin["obs_norm.mean"], end["obs_norm.mean"])  # the started actor's inputs stay as it knew them
    assert not torch.equal(begin["actor.0.weight"], end["actor.0.weight"])

    capsys.readouterr()
    assert train_main(["--algo", "eco", "--iterations", "1", "--init-from", str(start / "checkpoint.pt"),
                       "--out", str(tmp_path / "bad"), *SMALL, "--obs-frames", "5"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--obs-frames 15" in err and len(err.splitlines()) == 1


def test_critic_warmup_keeps_the_actor(tmp_path):
    start = tmp_path / "start"
    assert train_main(["--algo", "ppo", "--iterations", "1", "--no-curriculum", "--out", str(start), *SMALL]) == 0
    out = tmp_path / "warm"
    assert train_main(["--algo", "ppo", "--iterations", "1", "--init-from", str(start / "checkpoint.pt"),
                       "--critic-warmup", "5", "--out", str(out), *SMALL]) == 0
    begin = torch.load(start / "checkpoint.pt", weights_only=False)["policy"]
    end = torch.load(out / "checkpoint.pt", weights_only=False)["policy"]
    assert all(torch.equal(begin[k], end[k]) for k in begin if k.startswith("actor."))
    assert torch.equal(begin["log_std"], end["log_std"])  # without --init-std the start's own std carries over


def test_resume_can_start_an_energy_phase_and_records_it(tmp_path):
    import json

    ppo, eco = tmp_path / "ppo", tmp_path / "eco"
    for algo, out in (("ppo", ppo), ("eco", eco)):
        assert train_main(["--algo", algo, "--iterations", "1", "--no-curriculum", "--out", str(out), *SMALL]) == 0
    assert train_main(["--resume", str(ppo), "--iterations", "2", "--energy-coef", "0.02", "--no-progress"]) == 0
    assert dict(map(tuple, json.loads((ppo / "config.json").read_text())["env"]["reward_scales_override"]))["energy"] == -0.02
    assert json.loads((ppo / "phases.json").read_text())[0]["energy_coef"] == 0.02
    assert train_main(["--resume", str(eco), "--iterations", "4", "--energy-schedule", "240,48,1,3", "--no-progress"]) == 0
    assert [float(r["energy_limit_w"]) for r in rows(eco / "progress.csv")][1:] == pytest.approx([10.0, 6.0, 2.0])
    assert json.loads((eco / "phases.json").read_text())[0]["energy_limit_schedule"] == [10.0, 2.0, 1, 3]


def test_bench_prints_every_layer_and_the_machine_readable_last_line(capsys):
    import re

    from controllers.eco_policy.bench import main as bench_main

    bench_main(["--num-envs", "8", "--seconds", "0.05", "--iterations", "1", "--threads", "1"])
    lines = capsys.readouterr().out.strip().splitlines()
    assert any("physics ceiling" in ln for ln in lines) and any("one iteration:" in ln for ln in lines)
    assert any(re.search(r"cores busy: collection \d\.\d\d, update \d\.\d\d of \d", ln) for ln in lines)
    assert any(re.search(r"one update of the batch: fp32 [\d.]+ s, bf16 [\d.]+ s", ln) for ln in lines)
    assert re.fullmatch(r"whole loop 2 ms: \d+ policy steps/s, ratio \d+\.\d+ of the physics ceiling", lines[-1])


def test_every_config_field_is_a_flag_with_its_default_and_sets_the_config(tmp_path, capsys):
    from controllers.eco_policy.training.config_fields import leaf_fields
    from controllers.eco_policy.training.cli import SET_BY_FLAGS, make_parser
    from controllers.eco_policy.training.config import TrainConfig

    text = make_parser().format_help()
    for name, default, doc in leaf_fields(TrainConfig()):
        if name in SET_BY_FLAGS or isinstance(default, dict):
            continue
        flag = "--" + name.replace("_", "-")
        assert flag in text, flag
        assert doc, f"{name} has no docstring for its help text"
    assert "(default: 2)" in text.split("--algo.num-epochs")[-1].split("--")[0]  # AlgoConfig.num_epochs
    out = tmp_path / "run"
    assert train_main(["--algo", "ppo", "--iterations", "1", "--no-curriculum", "--out", str(out), *SMALL,
                       "--algo.num-epochs", "3", "--env.randomization.floor-friction", "0.5,1.5",
                       "--env.perturbations.push-interval-s", "none", "--reward-scale", "track_vel_hard=2.0"]) == 0
    import json

    cfg = json.loads((out / "config.json").read_text())
    assert cfg["algo"]["num_epochs"] == 3
    assert cfg["env"]["randomization"]["floor_friction"] == [0.5, 1.5]
    assert cfg["env"]["perturbations"]["push_interval_s"] is None
    assert ["track_vel_hard", 2.0] in cfg["env"]["reward_scales_override"]  # next to PPO's energy penalty
    with pytest.raises(SystemExit):
        train_main(["--reward-scale", "no_such_term=1", "--out", str(tmp_path / "bad"), *SMALL])
    capsys.readouterr()
    assert train_main(["--resume", str(out), "--iterations", "2", "--algo.num-epochs", "4"]) == 2
    err = capsys.readouterr().err.strip()
    assert "fixed at --resume" in err and len(err.splitlines()) == 1
    assert train_main(["--resume", str(out), "--iterations", "2", "--reward-scale", "low_speed=1"]) == 2
    assert "--reward-scale: configuration fields are fixed" in capsys.readouterr().err


def test_help_is_grouped_with_a_short_usage_line():
    from controllers.eco_policy.training.cli import make_parser

    text = make_parser().format_help()
    usage = text.split("\n\n")[0]
    assert len(usage.splitlines()) == 1 and len(usage) < 100
    for heading in ("run:", "commands, reward and energy:", "training wheels (curriculum, from scratch):",
                    "starting from a walker (--init-from):", "configuration fields: --algo.*:",
                    "configuration fields: --env.randomization.*:"):
        assert "\n" + heading + "\n" in text, heading
    algo_group = text.split("configuration fields: --algo.*:")[1].split("\n\n")[0]
    assert "--algo.num-epochs" in algo_group and "--env." not in algo_group


def test_model_card_says_whether_the_energy_constraint_bound_and_held():
    from controllers.eco_policy.package import constraint_lines

    cfg = {"env": {"episode_length_s": 24.0, "reward_scales_override": []},
           "algo": {"algo": "eco", "standardize_cost_advantages": True, "mirror_limit": 0.05},
           "energy_limit_schedule": [9.0, 2.5, 20, 170]}
    progress = {"iteration": [1, 2, 3], "energy_limit_w": [9.0, 5.0, 2.5], "lambda_energy": [0.0, 0.2, 0.3],
                "lambda_mirror": [0.0, 0.0, 0.1], "energy_cost_w": [2.6, 2.6, 2.6]}
    card = "\n".join(constraint_lines(progress, cfg))
    assert "60 J per 24 s" in card and "216 J at iteration 20" in card
    assert "> 0 from iteration 2" in card and "at the threshold** (+4%" in card
    slack = "\n".join(constraint_lines({**progress, "energy_cost_w": [1.0] * 3, "lambda_energy": [0.0] * 3}, cfg))
    assert "never bound" in slack and "slack" in slack
    overshot = "\n".join(constraint_lines({**progress, "energy_cost_w": [1.0] * 3}, cfg))
    assert "below the threshold** (-60%) after the constraint bound" in overshot and "slack" not in overshot
    assert "not satisfied" in "\n".join(constraint_lines({**progress, "energy_cost_w": [4.0] * 3}, cfg))
    ppo = {"env": {"episode_length_s": 24.0, "reward_scales_override": [["energy", -0.03]]},
           "algo": {"algo": "ppo", "mirror_weight": 0.1}}
    assert "mu_e = 0.03" in constraint_lines(progress, ppo)[0] and "lambda 0 by construction" in constraint_lines(progress, ppo)[1]


def test_model_card_phase_rows_say_what_each_gate_measured():
    from controllers.eco_policy.package import phase_entry_text

    gate = {"iteration": 313, "env_steps": 7689408, "wall_s": 4420.0, "phase": "energy", "reason": "gate",
            "measured_before": {"speed_ratio": 1.0118, "energy_cost_w": 21.0567, "time_between_falls_s": 144.0}}
    assert phase_entry_text(gate) == ("phase **energy** (gate): the last 10 iterations before it at 1.01 x the command, "
                                      "21.06 W, a fall every 144 s per robot")
    assert phase_entry_text({"iteration": 0, "env_steps": 0, "wall_s": 0.0, "phase": "walk", "reason": "start"}) \
        == "phase **walk** (start)"
    resumed = {"iteration": 300, "env_steps": 1, "wall_s": 1.0, "energy_limit_w": 2.5}
    assert phase_entry_text(resumed) == "phase from here: energy_limit_w = 2.5"


def test_a_committed_log_folder_gets_a_card_with_the_energy_terms(tmp_path):
    import json

    from controllers.eco_policy.package import probe_card

    run = tmp_path / "b60J" / "seed0"
    run.parent.mkdir()
    assert train_main(["--algo", "eco", "--iterations", "2", "--energy-threshold", "60", "--out", str(run), *SMALL]) == 0
    card = probe_card(run, "a note").read_text()
    assert card.startswith("# probe: b60J") and "2 iterations" in card and "60 J per 24 s" in card
    assert ("never bound" in card or "> 0 from iteration" in card) and card.rstrip().endswith("a note")
    assert json.loads((run / "config.json").read_text())["algo"]["algo"] == "eco"
