"""The energy-robustness trade-off joins the comparison's power and the push sweep's weakest push."""

from evaluation import tradeoff


def test_points_join_power_and_weakest_push_per_controller(tmp_path):
    power = {"groups": [
        {"controller": "eco", "speed_cmd_mps": 0.15, "power_mean_w_mean": 2.0, "power_mean_w_ci95": 0.1,
         "speed_mean_mps_mean": 0.149, "falls": 0, "runs": 3},
        {"controller": "eco", "speed_cmd_mps": 0.1, "power_mean_w_mean": 1.5, "power_mean_w_ci95": 0.1,
         "speed_mean_mps_mean": 0.1, "falls": 0, "runs": 3},
        {"controller": "mpc", "speed_cmd_mps": 0.15, "power_mean_w_mean": 9.0, "power_mean_w_ci95": 0.2,
         "speed_mean_mps_mean": 0.15, "falls": 1, "runs": 3},
    ]}
    pushes = {"weakest": [
        {"controller": "eco", "weakest_force_n": 18.0, "weakest_direction_deg": 270.0, "weakest_liftoff": "left"},
        {"controller": "mpc", "weakest_force_n": 11.0, "weakest_direction_deg": 90.0, "weakest_liftoff": "right"},
    ]}
    rows = tradeoff.points(power["groups"], pushes["weakest"], 0.15, {"eco": "70 J"})
    assert [(r["controller"], r["power_w"], r["weakest_push_n"]) for r in rows] == [("eco", 2.0, 18.0), ("mpc", 9.0, 11.0)]
    args = tradeoff.parse_args(["--out", str(tmp_path)])
    args.argv = ["--out", str(tmp_path)]
    figure = tradeoff.write_outputs(tmp_path, rows, args)
    table = (tmp_path / "tradeoff.md").read_text()
    assert figure.exists() and "| mpc |  | 9.00 ± 0.20 | 0.150 | 1/3 | 11 |" in table and "| eco | 70 J | 2.00" in table


def test_energy_budget_reads_the_threshold_or_the_penalty_from_the_training_config():
    env = {"episode_length_s": 24.0, "reward_scales_override": [["tracking_mean_vel", 6.0], ["energy", -0.1]]}
    eco = {"algo": {"algo": "eco", "energy_limit_w": 100 / 24}, "env": env, "energy_limit_schedule": [100 / 24, 80 / 24, 0, 9]}
    assert tradeoff.energy_budget(eco) == "80 J" and tradeoff.energy_budget(eco, 90 / 24) == "90 J"
    assert tradeoff.energy_budget({"algo": {"algo": "eco", "energy_limit_w": 70 / 24}, "env": env}) == "70 J"
    assert tradeoff.energy_budget({"algo": {"algo": "ppo", "energy_limit_w": 3.0}, "env": env}) == "penalty 0.1"
    assert tradeoff.energy_budget({"algo": {"algo": "ppo"}, "env": {"episode_length_s": 24.0}}) == "no energy term"
    assert tradeoff.energy_budget(None) == ""
    assert tradeoff.controller_budget("eco") == "70 J" and tradeoff.controller_budget("mpc+speed") == ""
