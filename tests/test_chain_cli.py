"""The chain as users run it: the commands, list items in --set and --param, per-link
uncertainty, per-joint metrics, traces and figures, and bad chain input."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from fjm_cli.cli.main import app
from fjm_cli.sim.simulation import simulate

ROOT = Path(__file__).resolve().parents[1]
runner = CliRunner()
LINK = {"mass": 1.0, "length": 1.0, "com_distance": 0.5, "inertia": 0.08, "stiffness": 100.0,
        "motor_inertia": 0.5}  # fmt: skip


def arm(**extra) -> dict:
    exp = yaml.safe_load((ROOT / "configs/chain/2link-pd.yaml").read_text())
    exp["simulation"].update(duration=1.0, steady_state_from=0.5, record_every=100)
    exp.update(extra)
    return exp


def write(tmp: Path, data: dict, name: str = "arm") -> Path:
    p = tmp / f"{name}.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_run_writes_per_joint_trace_metrics_and_figures(tmp_path):
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    out = tmp_path / "run"
    r = invoke("run", write(tmp_path, arm()), "--out", out)
    assert r.exit_code == 0, r.output
    assert "joint 1" in r.output  # the table has a column per joint
    m = json.loads((out / "metrics.json").read_text())
    for key in ("itae", "max_ss_error", "tau_variation"):
        assert len(m["per_joint"][key]) == 2 and m[key] == max(m["per_joint"][key])
    with h5py.File(out / "trace.h5") as f:
        assert f.attrs["format"] == "fjm-trace/3" and f.attrs["plant_kind"] == "chain"
        assert f["q_l"].shape == (f["time"].shape[0], 2) and list(f["joint"][()]) == [0, 1]
    with xr.open_dataset(out / "trace.h5", engine="h5netcdf") as ds:
        assert ds["e1"].dims == ("time", "joint") and ds["e1"].attrs["units"] == "rad"
        e1 = ds["e1"].values
    # the trace against the metrics: |e1| at the recorded samples never exceeds the maximum
    assert np.abs(e1).max(axis=0) == pytest.approx(m["per_joint"]["max_abs_error"], rel=0.05)
    assert invoke("plot", out).exit_code == 0
    assert (out / "chain_tracking.png").exists() and (out / "chain_torques.png").exists()


def test_set_reaches_a_link_and_equals_the_api(tmp_path):
    out = tmp_path / "run"
    r = invoke("run", write(tmp_path, arm()), "--set", "plant.links.1.mass=2.5", "--out", out)
    assert r.exit_code == 0, r.output
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["plant"]["links"][1]["mass"] == 2.5 and cfg["plant"]["links"][0]["mass"] == 1.0
    exp = arm()
    exp["plant"]["links"][1]["mass"] = 2.5
    direct = simulate(exp, record=False).metrics
    got = json.loads((out / "metrics.json").read_text())
    assert got["itae"] == direct["itae"] and got["per_joint"] == direct["per_joint"]


def test_sweep_over_a_link_parameter_matches_fjm_run(tmp_path):
    src = write(tmp_path, arm())
    r = invoke("sweep", src, "--param", "plant.links.1.mass=0.5,2.0", "--out", tmp_path / "s")
    assert r.exit_code == 0, r.output
    rows = (tmp_path / "s" / "results.csv").read_text().splitlines()
    assert rows[0].startswith("point,plant.links.1.mass,")
    out = tmp_path / "one"
    assert invoke("run", src, "--set", "plant.links.1.mass=2.0", "--out", out).exit_code == 0
    itae = json.loads((out / "metrics.json").read_text())["itae"]
    assert repr(itae) in rows[2]


def test_compare_writes_a_per_joint_table(tmp_path):
    pd_ = write(tmp_path, arm(), "pd")
    none = write(tmp_path, arm(name="none", controller={"kind": "none"}), "none")
    r = invoke("compare", pd_, none, "--out", tmp_path / "c", "--no-plots")
    assert r.exit_code == 0, r.output
    joints = (tmp_path / "c" / "comparison_joints.csv").read_text().splitlines()
    assert joints[0].startswith("experiment,network,joint,itae") and len(joints) == 5
    assert "Per joint" in (tmp_path / "c" / "comparison.md").read_text()


def test_uncertainty_acts_per_link(tmp_path):
    """A mass step on link 1 changes link 1's mass alone, from its time on; a link torque on
    link 1 reaches joint 1 alone; a random torque shared by every joint draws per joint."""
    exp = arm(
        uncertainty={
            "links": [
                {},
                {
                    "parameters": {"mass": {"steps": [{"time": 0.5, "change": 0.5}]}},
                    "disturbances": {"link": {"steps": [{"time": 0.2, "value": 0.3}]}},
                },
            ],
            "disturbances": {"motor": {"random": {"std": 0.1, "seed": 5}}},
            "actuator": {"max_torque": [50.0, 1.0]},
        }
    )
    r = simulate(exp)
    t, mass, d_link, d_motor, tau = r.time, r["mass"], r["d_link"], r["d_motor"], r["tau"]
    assert np.all(mass[:, 0] == 1.0)
    assert np.all(mass[t < 0.5, 1] == 1.0) and np.all(mass[t >= 0.5, 1] == 1.5)
    assert np.all(d_link[:, 0] == 0.0)
    assert np.all(d_link[t >= 0.2, 1] == 0.3) and np.all(d_link[t < 0.2, 1] == 0.0)
    assert not np.array_equal(d_motor[:, 0], d_motor[:, 1]) and d_motor.std() > 0.01
    assert np.abs(tau[:, 1]).max() <= 1.0 and np.abs(tau[:, 0]).max() > 1.0


BAD = [
    (["--set", "plant.links.1.com_distance=2.0"], "plant.links[1]: com_distance (2.0) is longer"),
    (["--set", "plant.links.0.inertia=-1"], "plant.links[0].inertia"),
    (["--set", "plant.links.4.mass=1"], "plant.links.4: '4' is out of range"),
    (["--set", "plant.links=[]"], "plant.links"),
    (["--set", "reference=[{amplitude: 0.1}]"], "reference: a list of 1 references for 2 links"),
    (["--set", "controller={kind: exact}"], "not available for plant.kind chain"),
    (["--set", "uncertainty.noise={std: [0, 0, 0, 0, 0]}"], "uncertainty.noise.std has 5"),
    (["--set", "uncertainty.actuator={max_torque: [1, 2, 3]}"], "has 3 values for 2 joints"),
    (["--set", "uncertainty.links=[{}]"], "uncertainty.links has 1 items for 2 links"),
    (["--set", "uncertainty.parameters={link_inertia: {drift: {amplitude: 0.1}}}"], "link_inertia"),
]


@pytest.mark.parametrize(("args", "message"), BAD)
def test_bad_chain_input_is_one_clear_error(tmp_path, args, message):
    src = write(tmp_path, arm())
    r = invoke("run", src, *args, "--out", tmp_path / "never")
    assert r.exit_code == 2, r.output
    assert message in r.output and "Traceback" not in r.output
    assert str(src) in r.output
    assert not (tmp_path / "never").exists()


def test_single_link_rejects_chain_only_fields(tmp_path):
    src = ROOT / "configs/paper/cnn.yaml"
    for args, message in [
        (["--set", "reference=[{amplitude: 0.1}]"], "a list of references is for plant.kind chain"),
        (["--set", "uncertainty.links=[{}]"], "uncertainty.links is for plant.kind chain"),
        (["--set", "plant.links.0.mass=1"], "unknown field plant.links"),
    ]:
        r = invoke("run", src, *args, "--out", tmp_path / "never")
        assert r.exit_code == 2 and message in r.output, r.output


def test_the_robust_study_takes_chain_experiments(tmp_path):
    """``make robust-chain`` as it runs: the study's rows equal ``fjm run`` of the same case,
    and its amplitude case sets every joint's amplitude (a chain's reference is a list)."""
    import subprocess
    import sys

    from fjm_cli.io.config import load_experiment
    from fjm_cli.studies import robust

    pd = write(tmp_path, arm(), "pd")
    mn = yaml.safe_load((ROOT / "configs/chain/2link-model-neural.yaml").read_text())
    mn["simulation"].update(duration=0.2, steady_state_from=0.1, record_every=100)
    mn = write(tmp_path, mn, "mn")
    drift = ROOT / "configs/chain/scenarios/stiffness-drift.yaml"
    tasks = {case: (o, s) for _, case, o, s in robust._tasks(mn, [drift])}
    assert len(tasks) == 2 + 42 + 6  # the scenario, the amplitude, the grid, the sizes
    exp = load_experiment(mn, tasks["amplitude-1.0"][1])
    assert [r.amplitude for r in exp.references()] == [1.0, 1.0]
    out = tmp_path / "study"
    cmd = [sys.executable, "-m", "fjm_cli.studies.robust", "--out", out, "--jobs", "2", pd, "--",
           drift]  # fmt: skip
    done = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    bad = [*cmd[:-1], ROOT / "configs/chain/scenarios/payload.yaml"]  # its step is at 10 s
    refused = subprocess.run([str(c) for c in bad], capture_output=True, text=True)
    assert refused.returncode == 2 and "Traceback" not in refused.stderr
    assert refused.stderr.count("\n") == 1 and "steps[0].time (10.0) is after" in refused.stderr
    rows = {r["case"]: r for r in csv_rows(out / "results.csv")}
    assert set(rows) == {"stiffness-drift", "amplitude-1.0"}
    r = invoke("run", pd, "--overlay", drift, "--out", tmp_path / "run", "--json")
    assert r.exit_code == 0, r.output
    m = json.loads(r.stdout)["metrics"]
    assert float(rows["stiffness-drift"]["max_ss_error"]) == m["max_ss_error"]
    summary = (out / "summary.md").read_text()
    line = next(x for x in summary.splitlines() if x.startswith("| 2link-pd |"))
    assert "| stiffness-drift max ss |" in summary and f"| {m['max_ss_error']:.2g} |" in line
    ss = load_experiment(pd).simulation.steady_state_from  # the window it names is the runs'
    assert f"max |e1| for t >= {ss:g} s [rad]" in summary and ss != 15.0


def csv_rows(path: Path) -> list[dict]:
    import csv

    with path.open() as fh:
        return list(csv.DictReader(fh))
