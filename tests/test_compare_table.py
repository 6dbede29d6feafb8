"""`fjm compare` prints a table that fits a 100-column terminal; comparison.md keeps it all."""

from __future__ import annotations

from typer.testing import CliRunner

from fjm_cli.cli.main import app


def test_the_printed_table_fits_100_columns_and_the_file_keeps_everything(tmp_path):
    names = ["paper/cnn", "paper/rbf", "paper/rbf-liu", "robust/cnn", "baselines/pd"]
    out = tmp_path / "cmp"
    res = CliRunner().invoke(
        app,
        ["compare", *names, "--out", str(out), "--no-plots", "--set", "simulation.duration=0.5",
         "--set", "simulation.steady_state_from=0.0"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    assert max(len(x) for x in lines) <= 100, max(lines, key=len)
    md = (out / "comparison.md").read_text()
    assert max(len(x) for x in md.splitlines()) > 100  # the file is the whole, wide table
    for name in ("paper-cnn", "paper-rbf", "paper-rbf-liu", "robust-cnn", "pd"):
        assert name in res.stdout and name in md
    for metric in ("itae", "max_ss_error", "tau_variation"):
        assert any(x.startswith(metric + " ") for x in lines), metric
    assert "comparison.md" in res.output
