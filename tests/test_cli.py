"""The evaluation commands' shared flags: made from settings dataclasses, one-line errors."""

from dataclasses import dataclass, field
from pathlib import Path

import pytest

from evaluation import cli


@dataclass(frozen=True)
class Demo:
    speeds_mps: tuple[float, ...] = field(default=(0.1, 0.2), metadata=cli.option("speeds [m/s]", flag="--speeds",
                                                                                  parse=cli.numbers))
    runs: int = field(default=3, metadata=cli.option("runs of {what}"))
    mode: str = field(default="a", metadata=cli.option("a or b", choices=("a", "b")))
    tags: tuple[str, ...] = field(default=(), metadata=cli.option("repeatable", flag="--tag", action="append",
                                                                  parse=tuple))
    out: Path | None = field(default=None, metadata=cli.option("folder", parse=Path))
    verbose: bool = field(default=False, metadata=cli.option("talk"))

    def __post_init__(self):
        if self.runs < 1:
            raise cli.UsageError(f"--runs must be at least 1, got {self.runs}")


def parse(argv):
    return cli.settings_from(Demo, cli.parser_for("demo", "Demo.", Demo, what="a demo").parse_args(argv))


def test_flags_round_trip_into_the_settings():
    assert parse([]) == Demo()
    s = parse(["--speeds", "0.3,0.4", "--runs", "5", "--mode", "b", "--tag", "x", "--tag", "y", "--out", "o",
               "--verbose"])
    assert s == Demo(speeds_mps=(0.3, 0.4), runs=5, mode="b", tags=("x", "y"), out=Path("o"), verbose=True)
    assert cli.describe(s) == "speeds_mps=0.3,0.4, runs=5, mode=b, tags=x,y, out=o, verbose=True"
    assert cli.describe(Demo()) == "the defaults"


def test_help_shows_the_fields_help_and_defaults(capsys):
    with pytest.raises(SystemExit):
        parse(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--speeds SPEEDS speeds [m/s] (default: 0.1,0.2)" in text and "runs of a demo (default: 3)" in text


@pytest.mark.parametrize("argv, message", [
    (["--speeds", "fast"], "--speeds: must be comma-separated numbers"),
    (["--speeds", "0.1,inf"], "--speeds: needs at least one finite number"),
    (["--runs", "0"], "--runs must be at least 1"),
])
def test_a_bad_value_is_a_usage_error_naming_its_flag(argv, message, capsys):
    assert cli.run_command(lambda: parse(argv) and 0) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and message in err and len(err.splitlines()) == 1


def test_the_out_folder_is_checked_before_anything_is_written(tmp_path):
    with pytest.raises(cli.UsageError, match="create it first"):
        cli.output_folder(tmp_path / "no" / "out", "compare")
    (tmp_path / "file").write_text("x")
    with pytest.raises(cli.UsageError, match="is a file"):
        cli.check_out_dir(tmp_path / "file")
    assert cli.output_folder(tmp_path / "out", "compare").is_dir()
