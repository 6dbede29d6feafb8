"""The command line: happy paths, bad input (exit 2, field named, nothing written), the gate."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from conftest import LIU_RBF, PAPER_CNN, short
from typer.testing import CliRunner

from fjm_cli.cli.main import app

runner = CliRunner()


def write(tmp: Path, name: str, data: dict | str) -> Path:
    p = tmp / f"{name}.yaml"
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return p


def invoke(*args: str):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture
def cnn(tmp_path: Path) -> Path:
    return write(tmp_path, "cnn", short(PAPER_CNN, 1.0))


@pytest.fixture
def rbf(tmp_path: Path) -> Path:
    return write(tmp_path, "rbf", short(LIU_RBF, 1.0))


def test_run_writes_trace_metrics_and_config(tmp_path, cnn):
    out = tmp_path / "run"
    r = invoke("run", cnn, "--out", out)
    assert r.exit_code == 0, r.output
    assert {p.name for p in out.iterdir()} == {
        "trace.h5",
        "metrics.json",
        "config.yaml",
        ".fjm.json",
    }
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok" and m["t_end"] == pytest.approx(1.0) and m["itae"] > 0
    resolved = yaml.safe_load((out / "config.yaml").read_text())
    assert resolved["controller"]["adaptation"]["eta"] == 150.0  # defaults are written out
    assert "itae" in r.output


def test_run_default_folder_is_name_and_hash(tmp_path, cnn, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert invoke("run", cnn, "-q").exit_code == 0
    (folder,) = list((tmp_path / "results").iterdir())
    assert folder.name.startswith("paper-cnn-") and len(folder.name) == len("paper-cnn-") + 8


def test_set_overrides_and_kind_switch(tmp_path, cnn):
    out = tmp_path / "o"
    r = invoke(
        "run",
        cnn,
        "--out",
        out,
        "--set",
        "controller.approximator.kind=rbf",
        "--set",
        "controller.gains.k1=2.5",
    )
    assert r.exit_code == 0, r.output
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["controller"]["approximator"]["kind"] == "rbf"
    assert cfg["controller"]["approximator"]["nodes"] == 5
    assert cfg["controller"]["gains"]["k1"] == 2.5


def test_diverged_run_exits_1_and_keeps_its_files(tmp_path, cnn):
    out = tmp_path / "d"
    r = invoke("run", cnn, "--out", out, "--set", "simulation.dt=0.01")
    assert r.exit_code == 1, r.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "diverged" and m["itae"] is None and 0 < m["diverged_at"] < 1


BAD = {
    "malformed YAML": ("name: x\nplant: [1, 2\n", [], "malformed YAML"),
    "unknown key": ({"name": "x", "plant": {"inertia": 1.0}}, [], "plant.inertia"),
    "wrong type": ({"name": "x", "simulation": {"dt": "fast"}}, [], "simulation.dt"),
    "negative inertia": ({"name": "x", "plant": {"link_inertia": -1.0}}, [], "plant.link_inertia"),
    "dt <= 0": ({"name": "x", "simulation": {"dt": 0.0}}, [], "simulation.dt"),
    "dt > duration": (
        {"name": "x", "simulation": {"dt": 2.0, "duration": 1.0, "steady_state_from": 0.5}},
        [],
        "simulation",
    ),
    "NaN": (
        {"name": "x", "controller": {"gains": {"k2": float("nan")}}},
        [],
        "controller.gains.k2",
    ),
    "bad --set path": ({"name": "x"}, ["--set", "controller.gain.k1=2"], "controller.gain"),
    "bad gamma shape": (
        {"name": "x", "controller": {"adaptation": {"gamma": [1.0, 2.0]}}},
        [],
        "controller.adaptation.gamma",
    ),
    "bad centres": (
        {
            "name": "x",
            "controller": {"approximator": {"kind": "rbf", "nodes": 2, "centers": [[0, 0, 0, 0]]}},
        },
        [],
        "controller.approximator",
    ),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_exits_2_names_the_field_and_writes_nothing(tmp_path, case):
    data, extra, needle = BAD[case]
    src = write(tmp_path, "bad", data)
    out = tmp_path / "out"
    r = invoke("run", src, "--out", out, *extra)
    assert r.exit_code == 2, r.output
    assert needle in r.output
    assert str(src) in r.output or "--set" in r.output
    assert not out.exists()
    assert not any(p.name.startswith(".out") for p in tmp_path.iterdir())


def test_bad_set_path_suggests_the_nearest_keys(tmp_path, cnn):
    r = invoke("run", cnn, "--out", tmp_path / "o", "--set", "controller.gains.k5=1")
    assert r.exit_code == 2
    assert "controller.gains.k1" in r.output or "controller.gains.k4" in r.output


def test_missing_file_exits_2(tmp_path):
    r = invoke("run", tmp_path / "nope.yaml", "--out", tmp_path / "o")
    assert r.exit_code == 2
    assert "nope.yaml" in r.output
    assert not (tmp_path / "o").exists()


def test_non_empty_output_folder_is_refused_without_force(tmp_path, cnn):
    out = tmp_path / "full"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    r = invoke("run", cnn, "--out", out)
    assert r.exit_code == 2 and "not empty" in r.output
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    r = invoke("run", cnn, "--out", out, "--force", "-q")  # not fjm's folder: refused
    assert r.exit_code == 2 and "not a folder fjm wrote" in r.output
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    mine = tmp_path / "mine"
    assert invoke("run", cnn, "--out", mine, "-q").exit_code == 0
    (mine / "notes.txt").write_text("a user's file in fjm's folder")
    r = invoke("run", cnn, "--out", mine, "--force", "-q")  # --force replaces fjm's files only
    assert r.exit_code == 2 and "notes.txt" in r.output
    assert (mine / "notes.txt").exists() and (mine / "trace.h5").exists()
    (mine / "notes.txt").unlink()
    assert invoke("run", cnn, "--out", mine, "--force", "-q").exit_code == 0


def test_compare_writes_table_figures_and_gates_both_ways(tmp_path, cnn, rbf):
    out = tmp_path / "cmp"
    r = invoke("compare", cnn, rbf, "--out", out, "--gate", "itae")
    assert r.exit_code in (0, 3), r.output
    rows = (out / "comparison.csv").read_text().splitlines()
    assert rows[0].startswith("experiment,network,status,t_end,itae")
    assert len(rows) == 3
    for fig in (
        "fig1_link_states",
        "fig2_motor_states",
        "fig3_tracking",
        "fig4_tracking_error",
        "torque",
        "networks",
        "adaptation",
    ):
        assert (out / f"{fig}.png").stat().st_size > 1000
    itae = {}
    for line in rows[1:]:
        cells = line.split(",")
        itae[cells[0]] = float(cells[4])
    first_wins = itae["paper-cnn"] < itae["liu-rbf"]
    assert r.exit_code == (0 if first_wins else 3)
    # the same pair in the other order must give the other answer
    r2 = invoke("compare", rbf, cnn, "--out", tmp_path / "cmp2", "--gate", "itae", "--no-plots")
    assert r2.exit_code == (3 if first_wins else 0), r2.output


def test_compare_refuses_different_plants(tmp_path, cnn):
    other = short(LIU_RBF, 1.0)
    other["plant"] = {"stiffness": 10.0}
    src = write(tmp_path, "other", other)
    r = invoke("compare", cnn, src, "--out", tmp_path / "c")
    assert r.exit_code == 2 and "plant.stiffness" in r.output
    assert not (tmp_path / "c").exists()


def test_compare_rejects_unknown_gate_metric(tmp_path, cnn, rbf):
    r = invoke("compare", cnn, rbf, "--gate", "speed", "--out", tmp_path / "c")
    assert r.exit_code == 2 and "speed" in r.output


def test_plot_run_trace_and_comparison(tmp_path, cnn, rbf):
    run_dir = tmp_path / "run"
    assert invoke("run", cnn, "--out", run_dir, "-q").exit_code == 0
    r = invoke("plot", run_dir, "--format", "pdf")
    assert r.exit_code == 0, r.output
    assert (run_dir / "fig3_tracking.pdf").read_bytes()[:4] == b"%PDF"
    figs = tmp_path / "figs"
    assert invoke("plot", run_dir / "trace.h5", "--out", figs).exit_code == 0
    assert (figs / "fig1_link_states.png").read_bytes()[:4] == b"\x89PNG"
    cmp_dir = tmp_path / "cmp"
    assert invoke("compare", cnn, rbf, "--out", cmp_dir, "--no-plots", "-q").exit_code == 0
    assert invoke("plot", cmp_dir).exit_code == 0
    assert (cmp_dir / "networks.png").exists()
    assert invoke("plot", tmp_path / "nothing").exit_code == 2


def test_trace_layout_is_plain_hdf5(tmp_path, cnn):
    out = tmp_path / "run"
    assert invoke("run", cnn, "--out", out, "-q").exit_code == 0
    with h5py.File(out / "trace.h5", "r") as f:
        assert f["time"].attrs["units"] == "s"
        assert f["q_l"].attrs["units"] == "rad"
        assert f["q_l"].dims[0][0].name == "/time" and f["q_l"].dims[1][0].name == "/joint"
        assert f["q_l"].shape == (f["time"].shape[0], 1) and list(f["joint"][()]) == [0]
        assert f.attrs["plant_kind"] == "single-link" and f.attrs["joints"] == 1
        assert f["tau"].compression == "gzip" and f["tau"].chunks
        assert yaml.safe_load(f.attrs["experiment_yaml"])["name"] == "paper-cnn"
        assert f.attrs["fjm_version"] and f.attrs["created"]
        assert f.attrs["format"] == "fjm-trace/3" and f.attrs["Conventions"] == "CF-1.8"


def test_trace_opens_in_xarray_with_time_and_units(tmp_path, cnn):
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    out = tmp_path / "run"
    assert invoke("run", cnn, "--out", out, "-q").exit_code == 0
    from fjm_cli.io.trace import read_trace

    r = read_trace(out / "trace.h5")
    with xr.open_dataset(out / "trace.h5", engine="h5netcdf") as ds:
        assert set(ds.coords) == {"time", "joint"} and ds.time.attrs["units"] == "s"
        assert set(ds.data_vars) == set(r.signals) - {"time"}
        for name in ds.data_vars:
            assert ds[name].dims == ("time", "joint") and ds[name].attrs["units"] == r.units[name]
            np.testing.assert_array_equal(ds[name].values[:, 0], r[name])
        assert ds.attrs["Conventions"] == "CF-1.8"
        mine = r.to_xarray()  # the two routes give the same thing
        assert mine.sizes == ds.sizes and set(mine.data_vars) == set(ds.data_vars)
        for name in ds.data_vars:
            assert mine[name].dims == ds[name].dims, name
            np.testing.assert_array_equal(mine[name].values, ds[name].values)
            assert mine[name].attrs["units"] == ds[name].attrs["units"]
        np.testing.assert_array_equal(mine.joint.values, ds.joint.values)


@pytest.mark.parametrize("fmt", ["fjm-trace/1", "fjm-trace/2"])
def test_old_traces_still_read_and_plot(tmp_path, cnn, fmt):
    """fjm-trace/1 kept 1-D signals under /signals/, fjm-trace/2 at the root: the reader and
    fjm plot take both, and read them as the new layout."""
    out = tmp_path / "run"
    assert invoke("run", cnn, "--out", out, "-q").exit_code == 0
    old = tmp_path / "old" / "trace.h5"
    old.parent.mkdir()
    with h5py.File(out / "trace.h5", "r") as src, h5py.File(old, "w") as dst:
        for k, v in src.attrs.items():
            if k not in ("plant_kind", "joints"):
                dst.attrs[k] = v
        dst.attrs["format"] = fmt
        t = dst.create_dataset("time", data=src["time"][()])
        t.attrs["units"] = "s"
        t.make_scale("time")
        g = dst.create_group("signals") if fmt == "fjm-trace/1" else dst
        for name, ds in src.items():
            if isinstance(ds, h5py.Dataset) and name not in ("time", "joint"):
                d = g.create_dataset(name, data=ds[()][:, 0])
                d.attrs["units"] = ds.attrs["units"]
                d.dims[0].attach_scale(t)
    from fjm_cli.io.trace import read_trace

    a, b = read_trace(out / "trace.h5"), read_trace(old)
    assert a.signals.keys() == b.signals.keys() and a.metrics == b.metrics
    for name in a.signals:
        np.testing.assert_array_equal(a[name], b[name])
    r = invoke("plot", old)
    assert r.exit_code == 0 and (old.parent / "fig4_tracking_error.png").exists()


def test_validate_prints_the_resolved_experiment(cnn):
    r = invoke("validate", cnn)
    assert r.exit_code == 0 and "alpha_init: 500.0" in r.output


def test_help_teaches():
    r = invoke("--help")
    assert r.exit_code == 0
    for cmd in ("run", "compare", "plot"):
        assert cmd in r.output
    assert "Exit codes" in r.output


def test_overlay_merges_a_scenario(tmp_path, cnn):
    ov = tmp_path / "sat.yaml"
    ov.write_text("uncertainty: {actuator: {max_torque: 0.05}}\n")
    out = tmp_path / "o"
    r = invoke("run", cnn, "--overlay", ov, "--out", out, "-q")
    assert r.exit_code == 0, r.output
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["uncertainty"]["actuator"]["max_torque"] == 0.05
    assert cfg["controller"]["approximator"]["kind"] == "chebyshev"
    assert json.loads((out / "metrics.json").read_text())["max_abs_tau"] <= 0.05


def test_every_scenario_file_is_a_valid_overlay():
    from fjm_cli.io.config import load_experiment

    root = Path(__file__).resolve().parents[1] / "configs"
    scenarios = sorted((root / "scenarios").glob("*.yaml"))
    assert len(scenarios) >= 6
    for sc in scenarios:
        for base in ("cnn", "rbf", "rbf-liu"):
            load_experiment(root / "paper" / f"{base}.yaml", overlays=[sc])
