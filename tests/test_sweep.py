"""Sweeps: spec parsing, expansion, isolated failures, resume after a kill, seeds, Dask."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from conftest import PAPER_CNN, short
from typer.testing import CliRunner

from fjm_cli.cli.main import app
from fjm_cli.studies.sweep import SweepError, expand, parse_spec, run_sweep

runner = CliRunner()
BASE = short(PAPER_CNN, 0.5, dt=1e-3)


def base_file(tmp: Path, data: dict | None = None) -> Path:
    p = tmp / "base.yaml"
    p.write_text(yaml.safe_dump(data or BASE))
    return p


def rows(folder: Path) -> list[dict[str, str]]:
    with open(folder / "results.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def cli_sweep(base: Path, *specs: str) -> list[str]:
    """The command line of a quiet one-process `fjm sweep` run as a subprocess."""
    params = [a for spec in specs for a in ("--param", spec)]
    cmd = [sys.executable, "-m", "fjm_cli.cli.main", "sweep", str(base), "-j", "1", "-q"]
    return [*cmd, "--no-plots", *params]


def invoke_sweep(tmp: Path, out: Path, *specs: str):
    """`fjm sweep` in-process on the default base experiment, one job."""
    params = [arg for spec in specs for arg in ("--param", spec)]
    return runner.invoke(app, ["sweep", str(base_file(tmp)), "-j", "1", "--out", str(out), *params])


def wait_for_rows(folder: Path, n: int, timeout: float = 120.0) -> None:
    """Poll a running sweep until its results.csv holds at least n rows."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if (folder / "results.csv").exists() and len(rows(folder)) >= n:
            return
        time.sleep(0.05)
    raise AssertionError(f"{folder}: fewer than {n} rows after {timeout} s")


def test_list_range_and_linspace_specs():
    spec = parse_spec(
        ["controller.gains.k1=1,2.5", "controller.adaptation.leakage=0.0:0.5:3"], BASE
    )
    assert spec.params[0].values == (1, 2.5)
    assert spec.params[1].values == (0.0, 0.25, 0.5)
    assert expand(spec) == [(1, 0.0), (1, 0.25), (1, 0.5), (2.5, 0.0), (2.5, 0.25), (2.5, 0.5)]


def test_wildcard_and_plus_set_several_fields():
    spec = parse_spec(["controller.gains.*=1.0,2.0"], BASE)
    assert [p[-1] for p in spec.params[0].paths] == ["k1", "k2", "k3", "k4"]
    spec = parse_spec(["controller.gains.k1+controller.gains.k2=1.0"], BASE)
    assert len(spec.params[0].paths) == 2


@pytest.mark.parametrize(
    "bad",
    [
        "controller.gains.k1",  # no values
        "controller.gains.k1=",  # empty
        "controller.gains.k1=1:2",  # START:STOP without NUM
        "controller.gains.k1=1:2:x",
        "controller.gains.k1=a..b",
        "controller.gains.k1=2..1",
        "controller.gains.k1=1,1",
        "plant.*.x=1",
    ],
)
def test_bad_specs_are_errors(bad):
    with pytest.raises(SweepError):
        parse_spec([bad], BASE)


def test_range_needs_random_and_random_is_seeded():
    with pytest.raises(SweepError):
        parse_spec(["controller.gains.k1=0.5..3"], BASE)
    a = expand(parse_spec(["controller.gains.k1=0.5..3"], BASE, 5, 7))
    b = expand(parse_spec(["controller.gains.k1=0.5..3"], BASE, 5, 7))
    c = expand(parse_spec(["controller.gains.k1=0.5..3"], BASE, 5, 8))
    assert a == b and a != c and len(a) == 5
    assert all(0.5 <= v[0] <= 3 for v in a)


def test_cli_bad_spec_exits_2(tmp_path):
    r = invoke_sweep(tmp_path, tmp_path / "s", "controller.gains.k1=1:2")
    assert r.exit_code == 2 and "START:STOP:NUM" in r.output
    r = invoke_sweep(tmp_path, tmp_path / "s2", "controller.gainz.k1=1")
    assert r.exit_code == 2 and "controller.gainz" in r.output


def test_diverged_and_failing_points_are_rows(tmp_path):
    folder = tmp_path / "s"
    # dt = 0.05 diverges; a negative stiffness is invalid -> status error
    run_sweep(
        base_file(tmp_path),
        ["simulation.dt=0.001,0.05", "plant.stiffness=7.47,-1.0"],
        folder,
        jobs=1,
    )
    got = {(r["simulation.dt"], r["plant.stiffness"]): r for r in rows(folder)}
    assert got[("0.001", "7.47")]["status"] == "ok"
    assert got[("0.05", "7.47")]["status"] == "diverged" and got[("0.05", "7.47")]["itae"] == ""
    err = got[("0.001", "-1.0")]
    assert err["status"] == "error" and "plant.stiffness" in err["error"]
    assert len(got) == 4


def test_a_different_spec_is_refused_on_an_existing_folder(tmp_path):
    folder = tmp_path / "s"
    run_sweep(base_file(tmp_path), ["controller.gains.k1=1.0,2.0"], folder, jobs=1)
    with pytest.raises(SweepError, match="different sweep spec"):
        run_sweep(base_file(tmp_path), ["controller.gains.k1=1.0,3.0"], folder, jobs=1)
    other = dict(BASE, name="other")
    with pytest.raises(SweepError, match="different base experiment"):
        run_sweep(base_file(tmp_path, other), ["controller.gains.k1=1.0,2.0"], folder, jobs=1)


def test_resume_after_a_kill_computes_every_point_once(tmp_path):
    base = base_file(tmp_path, short(PAPER_CNN, 8.0, dt=1e-4))  # ~0.2 s a point
    spec = ["controller.gains.*=0.8:2.0:4", "controller.adaptation.leakage=0.05,0.1,0.2"]
    args = cli_sweep(base, *spec)
    folder, log = tmp_path / "killed", tmp_path / "computed.log"
    env = {**os.environ, "FJM_SWEEP_LOG": str(log)}
    proc = subprocess.Popen([*args, "--out", str(folder)], env=env)
    wait_for_rows(folder, 4)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = {r["point"] for r in rows(folder)}
    assert 4 <= len(before) < 12, "the kill should land part-way"
    log.write_text("")
    subprocess.run([*args, "--out", str(folder)], env=env, check=True)
    recomputed = log.read_text().split()
    assert not set(recomputed) & before, "finished points were computed again"
    assert sorted(map(int, recomputed)) == sorted(set(range(12)) - set(map(int, before)))
    # the rows equal those of an uninterrupted run
    clean = tmp_path / "clean"
    subprocess.run([*args, "--out", str(clean)], check=True)
    assert rows(folder) == rows(clean)


def test_parallel_pool_gives_the_same_rows_with_random_signals(tmp_path):
    noisy = dict(
        BASE,
        uncertainty={
            "noise": {"std": [1e-4] * 4, "seed": 5},
            "disturbances": {"motor": {"random": {"std": 0.01}}},
        },
    )
    spec = ["controller.gains.k1=1.0,1.5,2.0"]
    run_sweep(base_file(tmp_path, noisy), spec, tmp_path / "a", jobs=1)
    run_sweep(base_file(tmp_path, noisy), spec, tmp_path / "b", jobs=2)
    assert rows(tmp_path / "a") == rows(tmp_path / "b")


def test_sweeping_an_uncertainty_amplitude(tmp_path):
    overlay = tmp_path / "drift.yaml"
    overlay.write_text("uncertainty: {parameters: {stiffness: {drift: {amplitude: 0.1}}}}\n")
    out = tmp_path / "rob"
    run_sweep(
        base_file(tmp_path),
        ["uncertainty.parameters.stiffness.drift.amplitude=0.0,0.2"],
        out,
        jobs=1,
        overlays=[overlay],
    )
    got = rows(out)
    assert [r["uncertainty.parameters.stiffness.drift.amplitude"] for r in got] == ["0.0", "0.2"]
    assert got[0]["itae"] != got[1]["itae"]


def test_dask_local_cluster_gives_the_same_rows(tmp_path):
    distributed = pytest.importorskip("distributed")
    spec = ["controller.gains.k1=1.0,2.0", "controller.approximator.kind=chebyshev,rbf"]
    run_sweep(base_file(tmp_path), spec, tmp_path / "local", jobs=1)
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        run_sweep(
            base_file(tmp_path),
            spec,
            tmp_path / "dask",
            executor="dask",
            scheduler=cluster.scheduler_address,
        )
    assert rows(tmp_path / "local") == rows(tmp_path / "dask")


def test_cli_sweep_summary_and_plots(tmp_path):
    out = tmp_path / "s"
    r = invoke_sweep(
        tmp_path,
        out,
        "controller.approximator.kind=chebyshev,rbf",
        "controller.gains.*=1.0,2.0",
        "controller.adaptation.leakage=0.05,0.1",
    )
    assert r.exit_code == 0, r.output
    assert (out / "stability_map_itae.png").exists() and (out / "summary.md").exists()
    assert "bounded fraction" in r.output
    r = runner.invoke(app, ["plot", str(out), "--metric", "max_ss_error", "--format", "pdf"])
    assert r.exit_code == 0, r.output
    assert (out / "stability_map_max_ss_error.pdf").exists()
    one = tmp_path / "one"
    r = invoke_sweep(tmp_path, one, "controller.gains.k1=1.0,2.0")
    assert r.exit_code == 0 and (one / "sweep_itae.png").exists()


def test_ctrl_c_exits_130_and_the_sweep_resumes(tmp_path):
    # units of two points, five of them still to run when the signal goes: with the default
    # two units of four, the second had sometimes finished before the signal (CI's floors)
    base = base_file(tmp_path, short(PAPER_CNN, 20.0, dt=1e-4))
    args = [*cli_sweep(base, "controller.gains.k1=1.0:2.0:12"), "--batch", "2"]
    args += ["--out", str(tmp_path / "s")]
    proc = subprocess.Popen(args, stderr=subprocess.PIPE, text=True)
    wait_for_rows(tmp_path / "s", 2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "run the same command again" in err
    done = len(rows(tmp_path / "s"))
    assert 2 <= done < 12
    subprocess.run(args, check=True)
    assert [int(r["point"]) for r in rows(tmp_path / "s")] == list(range(12))


def test_save_traces_writes_one_trace_per_point(tmp_path):
    from fjm_cli.io.trace import read_trace

    out = tmp_path / "s"
    run_sweep(base_file(tmp_path), ["controller.gains.k1=1.0,2.0"], out, jobs=1, save_traces=True)
    traces = sorted((out / "traces").glob("point-*.h5"))
    assert [t.name for t in traces] == ["point-00000.h5", "point-00001.h5"]
    r = read_trace(traces[1])
    assert r.experiment["controller"]["gains"]["k1"] == 2.0
    assert r.metrics["itae"] == pytest.approx(float(rows(out)[1]["itae"]), rel=1e-15)
    assert r.time.size > 2  # a full trace, not just the end points


def test_a_pool_workers_warm_up_compiles_no_loop(tmp_path: Path) -> None:
    """A worker's start-up imports the loops' modules and compiles nothing: the first unit
    loads the loop it needs (a warm-up run of the default experiment had compiled the single
    link's neural loop into an empty cache, even for a chain sweep)."""
    code = "from fjm_cli.studies.sweep import _warm_up; _warm_up(); import sys; print(*sys.modules)"
    env = {**os.environ, "FJM_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True, timeout=300).stdout  # fmt: skip
    assert "fjm_cli.sim.simulation" in out.split()  # it did import the loops' modules
    assert not list(tmp_path.rglob("*.nbi")), "the warm-up compiled a loop"
