"""Controller plugins (issue 19), run the way a user runs them: a plugin file in a folder of
their own, named by an experiment file next to it, through the commands."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import invoke, one_line
from scipy.linalg import expm
from typer.testing import CliRunner

from fjm_cli import simulate

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples" / "controllers"
SHORT = {"dt": 1e-3, "duration": 1.0, "steady_state_from": 0.5}


@pytest.fixture
def lab(tmp_path: Path) -> Path:
    """A user's folder outside the repository with the two example plugins."""
    for name in ("pd.py", "feedback_linearization.py"):
        shutil.copy(EXAMPLES / name, tmp_path / name)
    return tmp_path


def experiment(folder: Path, controller: dict, name: str = "mine", **sim) -> Path:
    path = folder / f"{name}.yaml"
    path.write_text(
        yaml.safe_dump({"name": name, "controller": controller, "simulation": {**SHORT, **sim}})
    )
    return path


def metrics(out: Path) -> dict:
    return json.loads((out / "metrics.json").read_text())


def test_the_pd_plugin_is_the_builtin_pd_to_the_last_bit(lab: Path) -> None:
    plug = experiment(lab, {"kind": "plugin", "module": "pd.py", "params": {"kp": 40.0}}, "a")
    built = experiment(lab, {"kind": "pd", "kp": 40.0, "kd": 2.0}, "b")
    assert invoke("run", plug, "--out", lab / "ra", "-q").exit_code == 0
    assert invoke("run", built, "--out", lab / "rb", "-q").exit_code == 0
    ma, mb = metrics(lab / "ra"), metrics(lab / "rb")
    for k in ("itae", "iae", "ise", "rmse", "max_abs_error", "control_energy", "tau_variation"):
        assert ma[k] == mb[k], k  # bit for bit: the same operations in the same order
    ra, rb = simulate(plug), simulate(built)
    assert np.array_equal(ra["tau"], rb["tau"])
    assert np.array_equal(ra["theta_d"], rb["theta_d"])  # the plugin's own signal


def test_feedback_linearization_has_the_closed_form_error(lab: Path) -> None:
    """e = q_l - q_ld of the feedback-linearizing plugin obeys the linear ODE of its poles:
    [w, e, e', e'', e'''] evolves by expm(A t) from its initial value (derivation in the
    plugin's docstring), to the accuracy of RK4 at dt = 1e-4."""
    lam = 8.0
    exp = {
        "controller": {"kind": "plugin", "module": str(lab / "feedback_linearization.py"),
                       "params": {"lam": lam, "integral": 1}},
        "plant": {"initial_state": [0.02, 0.1, 0.0, 0.0]},
        "simulation": {"dt": 1e-4, "duration": 2.0, "steady_state_from": 1.0,
                       "record_every": 100},
    }  # fmt: skip
    r = simulate(exp)
    assert r.status == "ok"
    D, m, l, g, k = 1.35e-3, 0.2, 0.02, 9.8, 7.47  # the default plant section
    x1, x2, x3, x4 = 0.02, 0.1, 0.0, 0.0
    c = m * g * l / D
    y2 = -c * np.sin(x1) - k / D * (x1 - x3)
    y3 = -c * np.cos(x1) * x2 - k / D * (x2 - x4)
    amp, w = 0.2, 1.0  # the default reference 0.2 sin(t)
    s0 = np.array([0.0, x1, x2 - amp * w, y2, y3 + amp * w**3])
    a3, a2, a1, a0, ai = 5 * lam, 10 * lam**2, 10 * lam**3, 5 * lam**4, lam**5
    A = np.zeros((5, 5))
    A[0, 1] = A[1, 2] = A[2, 3] = A[3, 4] = 1.0
    A[4] = [-ai, -a0, -a1, -a2, -a3]
    e = np.array([(expm(A * t) @ s0)[1] for t in r.time])
    assert np.max(np.abs(r["e1"] - e)) < 1e-7 * np.max(np.abs(e))
    assert np.allclose(r["e_int"], [(expm(A * t) @ s0)[0] for t in r.time], atol=1e-9)


def test_every_command_takes_a_plugin(lab: Path) -> None:
    pd = experiment(lab, {"kind": "plugin", "module": "pd.py"}, "pdp")
    fl = experiment(lab, {"kind": "plugin", "module": "feedback_linearization.py"}, "flp")
    assert invoke("validate", pd).exit_code == 0
    r = invoke("compare", pd, fl, "--out", lab / "cmp", "--no-plots", "--json")
    assert r.exit_code == 0, r.output
    rows = json.loads(r.stdout)["rows"]
    assert [row["network"] for row in rows] == ["pd", "feedback_linearization"]
    r = invoke("sweep", pd, "-p", "controller.params.kp=10,40", "--out", lab / "sw", "-j", "1",
               "-q", "--no-plots")  # fmt: skip
    assert r.exit_code == 0, r.output
    with open(lab / "sw" / "results.csv", newline="") as fh:
        got = list(csv.DictReader(fh))
    assert [g["status"] for g in got] == ["ok", "ok"] and got[0]["itae"] != got[1]["itae"]
    sc = lab / "drift.yaml"
    sc.write_text(yaml.safe_dump({"uncertainty": {"parameters": {"stiffness": {
        "drift": {"amplitude": 0.2, "frequency": 1.0}}}}}))  # fmt: skip
    r = invoke("scenarios", pd, fl, "-S", sc, "--out", lab / "sc", "--no-plots", "-q")
    assert r.exit_code == 0, r.output
    assert (lab / "sc" / "drift" / "comparison.csv").is_file()
    r = invoke("run", fl, "--out", lab / "run", "-q")
    assert r.exit_code == 0
    r = invoke("plot", lab / "run", "-q")
    assert r.exit_code == 0, r.output
    pytest.importorskip("optuna")
    r = invoke("tune", pd, "-p", "controller.params.kp=5..60", "--objective", "itae",
               "--trials", "3", "-j", "1", "--out", lab / "tune", "-q")  # fmt: skip
    assert r.exit_code == 0, r.output
    best = yaml.safe_load((lab / "tune" / "best.yaml").read_text())
    assert 5 <= best["controller"]["params"]["kp"] <= 60


def test_the_template_runs_as_written(tmp_path: Path) -> None:
    r = invoke("init", "controller", "mylaw", "--out", tmp_path)
    assert r.exit_code == 0, r.output
    exp = experiment(tmp_path, {"kind": "plugin", "module": "mylaw.py", "params": {"kp": 40}})
    r = invoke("run", exp, "--out", tmp_path / "run", "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["metrics"]["status"] == "ok"
    one_line(invoke("init", "controller", "mylaw", "--out", tmp_path), 2, "exists")
    one_line(invoke("init", "controller", "my-law", "--out", tmp_path), 2, "identifier")


def test_an_edited_plugin_never_runs_stale(lab: Path) -> None:
    exp = experiment(lab, {"kind": "plugin", "module": "pd.py"}, "edit")
    out = lab / "run"
    first = json.loads(invoke("run", exp, "--out", out, "--json").stdout)
    again = json.loads(invoke("run", exp, "--out", out, "--json").stdout)
    assert again["cached"] is True
    src = (lab / "pd.py").read_text()
    (lab / "pd.py").write_text(src.replace("p.kd * (th1 - x[3])", "2.0 * p.kd * (th1 - x[3])"))
    r = invoke("run", exp, "--out", out, "--json")
    assert r.exit_code == 2 and "not empty" in r.output  # no stale cache hit
    edited = json.loads(invoke("run", exp, "--out", out, "--json", "--force").stdout)
    assert edited["cached"] is False
    assert edited["metrics"]["itae"] != first["metrics"]["itae"]  # the edited law ran
    fresh = experiment(lab, {"kind": "pd", "kp": 20.0, "kd": 4.0}, "kd4")
    assert (
        edited["metrics"]["itae"]
        == json.loads(invoke("run", fresh, "--out", lab / "kd4", "--json").stdout)["metrics"][
            "itae"
        ]
    )  # and it is the PD with the doubled kd, to the bit


BAD = {
    "syntax": ("def torque(p, plant, x, r, t, w)\n    return 0.0\n", "line 1", "syntax"),
    "no torque": ("PARAMS = {}\n", "no function torque", ""),
    "signature": ("def torque(p, x):\n    return 0.0\n", "line 1", "expected torque(p, plant"),
    "typing": (
        "def torque(p, plant, x, r, t, w):\n    return x.nope\n", "line 2", "numba cannot compile"
    ),
    "allocates": (
        "import numpy as np\n\ndef torque(p, plant, x, r, t, w):\n"
        "    return np.zeros(3)[0]\n", "line 4", "allocates",
    ),
    "rate too long": (
        "STATE_SIZE = 1\n\ndef torque(p, plant, x, r, t, w):\n    return 0.0\n\n"
        "def state_rate(p, plant, x, r, t, w, dw):\n    dw[0] = 0.0\n    dw[1] = 1.0\n",
        "writes beyond its 1 values", "",
    ),
    "rate too short": (
        "STATE_SIZE = 2\n\ndef torque(p, plant, x, r, t, w):\n    return 0.0\n\n"
        "def state_rate(p, plant, x, r, t, w, dw):\n    dw[0] = 0.0\n",
        "leaves 1 of its 2 values unwritten", "",
    ),
    "raises": ("raise RuntimeError('boom')\n", "line 1", "boom"),
    "exits": ("raise SystemExit(7)\n", "line 1", "SystemExit"),
}  # fmt: skip


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_plugin_is_one_line_and_nothing_is_written(tmp_path: Path, case: str) -> None:
    source, *words = BAD[case]
    (tmp_path / "bad.py").write_text(source)
    exp = experiment(tmp_path, {"kind": "plugin", "module": "bad.py"})
    out = tmp_path / "out"
    r = invoke("run", exp, "--out", out)
    one_line(r, 2, "bad.py", *[w for w in words if w])
    assert not out.exists()


def test_missing_plugins_and_undeclared_parameters(lab: Path) -> None:
    exp = experiment(lab, {"kind": "plugin", "module": "nowhere.py"})
    one_line(invoke("run", exp, "--out", lab / "o"), 2, "nowhere.py", "no such plugin file")
    exp = experiment(lab, {"kind": "plugin", "module": "pd.py", "params": {"kx": 1.0}})
    one_line(invoke("run", exp, "--out", lab / "o"), 2, "controller.params.kx", "kp, kd")
    exp = experiment(lab, {"kind": "plugin", "module": "pd.py", "params": {"kp": -1.0}})
    one_line(invoke("run", exp, "--out", lab / "o"), 2, "kp", "lower bound")
    exp = experiment(lab, {"kind": "plugin", "module": "feedback_linearization.py",
                           "params": {"integral": 0.5}})  # fmt: skip
    one_line(invoke("run", exp, "--out", lab / "o"), 2, "integral", "whole number")
    chain = lab / "chain.yaml"
    data = yaml.safe_load((ROOT / "configs" / "chain" / "2link-pd.yaml").read_text())
    data["controller"] = {"kind": "plugin", "module": "pd.py"}
    chain.write_text(yaml.safe_dump(data))
    one_line(invoke("run", chain, "--out", lab / "o"), 2, "single-link only")
    assert not (lab / "o").exists()


def test_dask_workers_in_their_own_processes_get_the_plugin(lab: Path) -> None:
    """A sweep on a real scheduler (worker processes that never loaded the plugin) gives the
    rows of the local sweep."""
    distributed = pytest.importorskip("distributed")
    from fjm_cli.studies.sweep import run_sweep

    exp = experiment(lab, {"kind": "plugin", "module": "pd.py"}, "dk")
    spec = ["controller.params.kp=10,40"]
    run_sweep(exp, spec, lab / "local", jobs=1)
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        run_sweep(exp, spec, lab / "dask", executor="dask", scheduler=cluster.scheduler_address)

    def rows(folder: Path) -> list[dict]:
        with open(folder / "results.csv", newline="") as fh:
            return list(csv.DictReader(fh))

    assert rows(lab / "local") == rows(lab / "dask")
    assert all(r["status"] == "ok" for r in rows(lab / "dask"))
