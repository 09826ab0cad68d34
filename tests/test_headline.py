"""The results page: one command, and the README's block is the page's, never copied by hand."""

import json
from pathlib import Path

import pytest

from evaluation import headline
from tests import test_push  # noqa: F401 (registers the stepping stand controller "tap_test")

ROOT = Path(__file__).resolve().parents[1]


def _group(controller, speed, power, falls=0, runs=2):
    metrics = {"speed_mean_mps": speed, "power_mean_w": power, "positive_power_w": 0.6 * power,
               "electrical_power_w": power + 10.0, "electrical_regen_power_w": power + 9.0, "cost_of_transport": 0.5,
               "electrical_power_low_w": power + 5.0, "electrical_power_high_w": power + 20.0,
               "electrical_regen_power_low_w": power + 4.0, "electrical_regen_power_high_w": power + 19.0}
    return {"controller": controller, "speed_cmd_mps": speed, "runs": runs, "falls": falls, "failures": 0,
            **{f"{k}_mean": v for k, v in metrics.items()}, **{f"{k}_ci95": 0.01 for k in metrics}}


def test_the_marked_block_is_replaced_and_nothing_else():
    text = f"# T\n\nbefore\n{headline.MARK_START}\nold numbers\n| a |\n{headline.MARK_END}\nafter\n"
    out = headline.replace_block(text, "\n| new | 1.0 |\n")
    assert out == f"# T\n\nbefore\n{headline.MARK_START}\n| new | 1.0 |\n{headline.MARK_END}\nafter\n"
    assert headline.replace_block(out, "| new | 1.0 |") == out  # running it twice changes nothing
    for bad in ("no markers", f"{headline.MARK_END}\n{headline.MARK_START}\n", f"{headline.MARK_START}\n" * 2 + headline.MARK_END):
        with pytest.raises(ValueError, match="exactly one"):
            headline.replace_block(bad, "x")


def test_the_projects_readme_has_the_block():
    text = (ROOT / "README.md").read_text()
    assert headline.replace_block(text, "x").count("\n") < text.count("\n")


def test_tables_from_a_tiny_fake_result():
    groups = {"nominal": [_group("eco", 0.1, 2.0), _group("ppo", 0.1, 4.0)],
              "varied": [_group("eco", 0.1, 2.1, falls=1), _group("ppo", 0.1, 4.2)]}
    table = headline.headline_table(groups, ["ppo", "eco"])
    rows = table.splitlines()
    # electrical: central coefficient, the band's ends in brackets (low 9 W, high 24 W)
    assert len(rows) == 4 and rows[2].startswith("| `ppo` | 0.10 | 0.100 | 4 | 2.4 | 14 (9-24) | 13 (8-23) | 0.50 | 0/2 / 0/2 |")
    assert rows[3].endswith("| 0/2 / 1/2 |")
    ratios = headline.ratio_table(groups["nominal"], "eco").splitlines()
    assert ratios[0] == "| power / `eco` | `ppo` 0.10 |" and len(ratios) == 2 + 8  # a row per model and band end
    assert ratios[2].startswith("| mechanical sum \\|tau qd\\| (paper) |")  # a "|" in a cell is escaped
    assert "| 2.00 |" in ratios[2] and ratios[4].endswith(f"| {14 / 12:.2f} |")  # electrical: 14 W / 12 W
    assert ratios[5].startswith("| electrical, no regeneration, low c = 1.22 W/(N m)^2 |") and ratios[5].endswith(f"| {9 / 7:.2f} |")
    assert ratios[6].startswith("| electrical, no regeneration, high c = 4.90") and ratios[6].endswith(f"| {24 / 22:.2f} |")
    compact = headline.ratio_table(groups["nominal"], "eco", band_in_cells=True).splitlines()
    assert len(compact) == 2 + 4 and compact[4].endswith(f"| {14 / 12:.2f} ({9 / 7:.2f}-{24 / 22:.2f}) |")
    assert "not measured" in headline.ratio_table(groups["nominal"], "mpc")
    pushes = {"thresholds": [{"controller": "ppo", "duration_s": 0.1, "direction_deg": d, "source": "grid", "threshold_n": f}
                             for d, f in ((0.0, 30.0), (90.0, 8.0))],
              "weakest": [{"controller": "ppo", "duration_s": 0.1, "weakest_force_n": 8.0, "weakest_direction_deg": 90.0,
                           "weakest_liftoff": "left"}]}
    table = headline.push_table(pushes["thresholds"], pushes["weakest"], ["ppo", "eco"])
    assert table.splitlines()[2] == "| `ppo` | 0.1 | 30 | 8 | 8 N at 90°, left lift-off |"


def test_the_readme_stays_within_150_lines_with_a_full_block():
    labels = ["mpc", "ppo", "eco"]
    groups = {c: [_group(c_, v, 1.0 + i) for i, c_ in enumerate(labels) for v in (0.1, 0.15, 0.2)]
              for c in headline.CONDITIONS}
    settings = headline.HeadlineSettings()
    pushes = {"weakest": [{"controller": c, "duration_s": 0.1, "weakest_force_n": 9.0, "weakest_direction_deg": 270.0,
                           "weakest_liftoff": "left"} for c in labels]}
    line = headline.push_line(pushes["weakest"], labels, settings)
    assert line.endswith("in the weakest of 8 directions: `mpc` 9 N at 270°, `ppo` 9 N at 270°, `eco` 9 N at 270°.")
    best = headline.best_variant_line(groups, "mpc", ["centroidal_mpc"], "eco")  # the block of the default settings
    block = headline.readme_block("Made by ...", headline.headline_table(groups, labels),
                                  headline.ratio_table(groups["nominal"], "eco", band_in_cells=True), line, settings, best)
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150
    assert len(headline.replace_block(readme, block).splitlines()) <= 150


def test_one_command_writes_the_page_and_the_readme_block(tmp_path, capsys):
    readme = tmp_path / "README.md"
    readme.write_text(f"# Mine\n{headline.MARK_START}\nstale\n{headline.MARK_END}\n## Set-up\n")
    out, work = tmp_path / "docs" / "results", tmp_path / "work"
    argv = ["--controllers", "tap_test,tests.test_push:Tap", "--reference", "tap_test", "--speeds", "0.0", "--runs", "1",
            "--duration-s", "1.5", "--warmup-s", "0.5", "--push-speed-mps", "0.0", "--push-directions", "1",
            "--push-max-force-n", "16", "--push-resolution-n", "8", "--jobs", "1",
            "--out", str(out), "--work", str(work), "--readme", str(readme)]
    assert headline.main(argv) == 0
    page, text = (out / "README.md").read_text(), readme.read_text()
    block = text.split(headline.MARK_START)[1].split(headline.MARK_END)[0].strip()
    assert "stale" not in text and text.endswith("## Set-up\n") and block.startswith("Made by `python -m evaluation.headline`")
    assert block.split("\n", 1)[1] in page  # the README's numbers are the page's
    assert "| `tap_test` | 0.00 |" in block and "| `tests.test_push:Tap` | 0.00 |" in block
    assert "electrical, no regeneration" in block and "`tests.test_push:Tap` 8 N at 0°" in block  # ratios, pushes
    assert "R / k_t² = 2.45 W/(N m)², in brackets at the ends of its band, 1.22-4.90" in block  # the band, explained
    assert "electrical, no regeneration, high c = 4.90 W/(N m)^2" in page  # the page's ratio rows at each end
    assert "| `tests.test_push:Tap` | 0.1 | 8 | 8 N at 0°, left lift-off |" in page
    assert "## Checkpoints and model" in page and "no checkpoint (model-based)" in page and "R / k_t^2" in page
    assert (out / "power_nominal.png").exists() and (out / "push_polar_0.1s.png").exists()
    assert json.loads((work / "varied" / "summary.json").read_text())["condition"]["name"] == "varied"

    # a second call resumes every run and writes the same tables
    assert headline.main(argv) == 0
    assert "resuming" in capsys.readouterr().err
    again = readme.read_text().split(headline.MARK_START)[1].split(headline.MARK_END)[0].strip()
    assert again.split("\n", 1)[1] == block.split("\n", 1)[1]


def test_a_readme_without_the_block_fails_before_any_run(tmp_path, capsys):
    readme = tmp_path / "README.md"
    readme.write_text("# no block\n")
    assert headline.main(["--readme", str(readme), "--work", str(tmp_path / "w"), "--out", str(tmp_path / "o")]) == 2
    assert "exactly one" in capsys.readouterr().err and not (tmp_path / "w").exists()


def test_the_estimate_counts_both_conditions_and_the_push_sweep():
    s = headline.HeadlineSettings(controllers="stand", speeds="0.1", runs=1, duration_s=30.0, push_directions="1",
                                  push_max_force_n=2.0, push_resolution_n=1.0, warmup_s=2.0)
    # 2 conditions x 30 s at 30x real time; push: 2 moments x (2 + 1 s walk + 1 direction x 2 trials x 3.1 s) at 30x
    cpu = 2 * 30.0 / 30.0 + 2 * (3.0 + 2 * 3.1) / 30.0
    assert headline.estimate_s(s, 1) == pytest.approx(3 * 5.0 + cpu)


def test_the_best_mpc_variant_is_the_least_power_without_a_fall():
    groups = {"nominal": [_group("eco", 0.1, 2.0), _group("mpc", 0.1, 9.0), _group("mpc_a", 0.1, 6.0),
                          _group("mpc_b", 0.1, 5.0), _group("eco", 0.2, 2.5), _group("mpc", 0.2, 10.0),
                          _group("mpc_a", 0.2, 7.0), _group("mpc_b", 0.2, 6.0)],
              "varied": [_group("mpc", 0.1, 9.5), _group("mpc_a", 0.1, 6.5), _group("mpc_b", 0.1, 5.5, falls=1),
                         _group("mpc", 0.2, 10.5), _group("mpc_a", 0.2, 7.5), _group("mpc_b", 0.2, 6.5)]}
    best = headline.best_variants(groups, ["mpc", "mpc_a", "mpc_b"])
    assert best[0.1]["controller"] == "mpc_a"  # mpc_b uses less but fell once under the varied condition
    assert best[0.2]["controller"] == "mpc_b"
    rows = headline.best_variant_table(groups, "mpc", ["mpc_a", "mpc_b"], "eco").splitlines()
    assert rows[0].startswith("| v_cmd [m/s] | `mpc` / `eco` (paper) | best MPC variant (no fall) |")
    assert rows[2].startswith("| 0.10 | 4.50 | `mpc_a` | 3.00 |") and rows[3].startswith("| 0.20 | 4.00 | `mpc_b` | 2.40 |")
    everyone_fell = {c: [dict(g, falls=1) for g in rows_] for c, rows_ in groups.items()}
    assert "no best MPC variant" in headline.best_variant_table(everyone_fell, "mpc", ["mpc_a", "mpc_b"], "eco")
    line = headline.best_variant_line(groups, "mpc", ["mpc_a", "mpc_b"], "eco")
    assert line.endswith("0.10 m/s `mpc_a` 3.00 (`mpc` 4.50), 0.20 m/s `mpc_b` 2.40 (`mpc` 4.00).")
    assert headline.best_variant_line(everyone_fell, "mpc", ["mpc_a"], "eco").startswith("No model-based variant")


def test_variants_are_measured_only_with_the_default_mpc():
    s = headline.HeadlineSettings(controllers="mpc,eco", mpc_variants="centroidal_mpc,mpc")
    assert s.variants == ["centroidal_mpc"] and s.compared == ["mpc", "eco", "centroidal_mpc"]
    assert s.compare_settings("nominal", Path("w"), 1).controllers == ("mpc", "eco", "centroidal_mpc")
    assert s.push_settings(Path("w"), 1).controllers == ("mpc", "eco")  # the push sweep stays on --controllers
    assert headline.HeadlineSettings(controllers="ppo,eco").variants == []


def test_one_command_reports_the_best_variant(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"# Mine\n{headline.MARK_START}\nstale\n{headline.MARK_END}\n")
    argv = ["--controllers", "tap_test,stand", "--reference", "stand", "--mpc-default", "tap_test",
            "--mpc-variants", "tests.test_push:Tap", "--speeds", "0.0", "--runs", "1", "--duration-s", "1.5",
            "--warmup-s", "0.5", "--push-speed-mps", "0.0", "--push-directions", "1", "--push-max-force-n", "16",
            "--push-resolution-n", "8", "--jobs", "1", "--out", str(tmp_path / "out"), "--work", str(tmp_path / "work"),
            "--readme", str(readme)]
    assert headline.main(argv) == 0
    block, page = readme.read_text(), (tmp_path / "out" / "README.md").read_text()
    assert "Best model-based variant without a fall (of `tap_test`, `tests.test_push:Tap`; nominal power / `stand`" in block
    assert "## The best model-based variant" in page
    assert "| v_cmd [m/s] | `tap_test` / `stand` (paper) | best MPC variant (no fall) |" in page
