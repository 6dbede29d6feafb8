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


def test_plot_overlays_existing_runs_without_running_them(tmp_path):
    """`fjm plot RUN RUN --out F` draws both runs' traces into the same figures."""
    import h5py

    def fjm(*args):
        return CliRunner().invoke(app, [str(a) for a in args])

    short = ["--set", "simulation.duration=1.0", "--set", "simulation.steady_state_from=0.0"]
    a, b = tmp_path / "a", tmp_path / "b"
    assert fjm("run", "paper/cnn", "--out", a, *short).exit_code == 0
    assert fjm("run", "robust/cnn", "--out", b, *short).exit_code == 0
    before = {p: p.stat().st_mtime_ns for p in (a / "trace.h5", b / "trace.h5")}
    res = fjm("plot", a, b / "trace.h5", "--out", tmp_path / "both")
    assert res.exit_code == 0, res.output
    assert (tmp_path / "both" / "fig4_tracking_error.png").stat().st_size > 10_000
    assert {p: p.stat().st_mtime_ns for p in before} == before  # nothing ran again
    with h5py.File(a / "trace.h5") as f:
        assert f.attrs["name"] == "paper-cnn"
    res = fjm("plot", a, b)
    assert res.exit_code == 2 and "--out" in res.output
    assert len(res.output.strip().splitlines()) == 1
    res = fjm("plot", a, a, "--out", tmp_path / "twice")
    assert res.exit_code == 2 and "both named" in res.output


def test_plot_overlays_sweep_rows_from_their_saved_traces(tmp_path):
    """`fjm plot SWEEP --points 0,2` draws those rows' kept traces together, each named by its
    swept value (two rows of one experiment would otherwise share a name and be refused)."""

    def fjm(*args):
        return CliRunner().invoke(app, [str(a) for a in args])

    short = ["--set", "simulation.duration=0.5", "--set", "simulation.steady_state_from=0.0"]
    kept, bare = tmp_path / "kept", tmp_path / "bare"
    k1 = ["--param", "controller.gains.k1=1.0,1.5,2.0", "-j", "1", "--no-plots", *short]
    assert fjm("sweep", "paper/cnn", "--out", kept, "--save-traces", *k1).exit_code == 0
    assert fjm("sweep", "paper/cnn", "--out", bare, *k1).exit_code == 0
    res = fjm("plot", kept, "--points", "0,2", "--out", tmp_path / "rows")
    assert res.exit_code == 0, res.output
    assert (tmp_path / "rows" / "fig4_tracking_error.png").stat().st_size > 10_000
    assert not (kept / "sweep_itae.png").exists()  # the rows, not the sweep's metric figure
    for args, words in [
        ((bare, "--points", "1"), "--save-traces"),
        ((kept, "--points", "7"), "no row for point 7"),
        ((kept, "--points", "one"), "not a point number"),
        ((tmp_path / "rows" / "..", "--points", "0"), "sweep folder"),
    ]:
        res = fjm("plot", *args, "--out", tmp_path / "bad")
        assert res.exit_code == 2 and words in res.output, res.output
        assert len(res.output.strip().splitlines()) == 1


def test_the_same_comparison_again_runs_into_its_own_folder(tmp_path, monkeypatch):
    """Without --out a comparison lands in a folder named after its experiments; the same
    command again replaces that folder (it holds this comparison), but never a file of yours."""
    monkeypatch.chdir(tmp_path)
    args = ["compare", "paper/cnn", "paper/rbf", "--no-plots", "--set",
            "simulation.duration=0.3", "--set", "simulation.steady_state_from=0.0"]  # fmt: skip
    assert CliRunner().invoke(app, args).exit_code == 0
    (folder,) = (tmp_path / "results").iterdir()
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0 and "holds this comparison" in res.output, res.output
    (folder / "mine.txt").write_text("keep")
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2 and "not empty" in res.output
    assert (folder / "mine.txt").read_text() == "keep"
