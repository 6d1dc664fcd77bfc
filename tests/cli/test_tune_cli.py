"""`qlearn tune` refuses a bad grid with exit status 2 and one sentence, nothing trained."""

from typer.testing import CliRunner

from qlearn.cli import app


def test_cli_bad_grid_exits_2_with_one_sentence(tmp_path):
    runner = CliRunner()
    for args, words in [(["--grid", "alpha=0.1,7"], "alpha=7.0 is outside its allowed range [0, 1]"),
                        (["--grid", "lambda=0.5"], "Unknown hyperparameter 'lambda'"),
                        (["--grid", "alpha"], "is not NAME=VALUES"),
                        (["--grid", "alpha=fast"], "neither a comma list of numbers")]:
        result = runner.invoke(app, ["tune", "Taxi-v4", *args, "--out", str(tmp_path / "o")])
        assert result.exit_code == 2, result.output
        assert words in result.output and "Traceback" not in result.output
