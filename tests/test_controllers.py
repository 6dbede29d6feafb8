"""The controller kinds against mathematics anyone can check: the exact-model limit against the
closed form of its linear error system, the PD on its flat trajectory and against DOP853, the
model-neural stages by finite differences, and the free response's conserved energy."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from fjm_cli import controllers as ctl
from fjm_cli.io.config import validate
from fjm_cli.sim.simulation import build, simulate


def experiment(controller: dict, duration: float, plant: dict | None = None, **sim) -> dict:
    return {
        "controller": controller,
        "plant": plant or {},
        "simulation": {"duration": duration, "steady_state_from": duration / 2, **sim},
    }


PLANTS = [
    {},  # the paper's (Liu's) plant
    {
        "link_inertia": 0.01,
        "mass": 0.5,
        "com_distance": 0.1,
        "stiffness": 20.0,
        "motor_inertia": 0.05,
    },
]
STARTS = [[0.0, 0.0, 0.0, 0.0], [0.1, -0.3, 0.05, 0.2]]
GAINS = [1.75, 3.0]


@pytest.mark.parametrize("plant", PLANTS, ids=["liu", "heavier"])
@pytest.mark.parametrize("x0", STARTS, ids=["rest", "offset"])
@pytest.mark.parametrize("k", GAINS)
def test_exact_tracking_error_is_the_closed_form_of_de_dt_equals_A_e(plant, x0, k):
    """de/dt = A e (eq. 20, 27), so e1 solves the companion system of det(sI - A), started
    from e1 and its first three derivatives, computed here from the plant alone."""
    exp = experiment(
        {"kind": "exact", "gains": dict.fromkeys(("k1", "k2", "k3", "k4"), k)},
        4.0,
        {**plant, "initial_state": x0},
        record_every=20,
        error_bound=None,  # the offset starts' transients pass pi rad; the closed form holds
    )
    r = simulate(exp)
    assert r.ok
    p = validate(exp).plant
    D, mgl, kk = p.link_inertia, p.mass * p.gravity * p.com_distance, p.stiffness
    x1, x2, x3, x4 = x0
    q = [0.0, 0.2, 0.0, -0.2]  # q_ld = 0.2 sin t and its derivatives at t = 0
    a = (-mgl * np.sin(x1) - kk * (x1 - x3)) / D  # link acceleration, eq. (1)
    da = (-mgl * np.cos(x1) * x2 - kk * (x2 - x4)) / D
    y0 = np.array([x1 - q[0], x2 - q[1], a - q[2], da - q[3]])
    A = np.array([[-k, 1, 0, 0], [-1, -k, 1, 0], [0, -1, -k, 1], [0, 0, -1, -k]], dtype=float)
    c = np.poly(A)  # s^4 + c1 s^3 + c2 s^2 + c3 s + c4
    M = np.zeros((4, 4))
    M[:3, 1:] = np.eye(3)
    M[3] = -c[:0:-1]
    e1 = np.array([(expm(M * t) @ y0)[0] for t in r.time])
    scale = np.abs(e1).max()
    assert scale > 1e-3
    assert np.abs(r["e1"] - e1).max() < 1e-6 * scale


def _flat_start(exp: dict) -> list[float]:
    """q_l = q_ld, q_r = theta_d, with their derivatives, at t = 0 (q_ld = 0.2 sin t)."""
    p = validate(exp).plant
    D, mgl, k = p.link_inertia, p.mass * p.gravity * p.com_distance, p.stiffness
    q, q1, q2, q3 = 0.0, 0.2, 0.0, -0.2
    th = q + (D * q2 + mgl * np.sin(q)) / k
    th1 = q1 + (D * q3 + mgl * np.cos(q) * q1) / k
    return [q, q1, th, th1]


def test_pd_on_the_flat_trajectory_stays_on_it():
    exp = experiment({"kind": "pd"}, 10.0, record_every=100)
    exp["plant"]["initial_state"] = _flat_start(exp)
    r = simulate(exp)
    assert r.ok and r.metrics["max_abs_error"] < 1e-8
    assert np.abs(r["q_r"] - r["theta_d"]).max() < 1e-8


def test_pd_from_a_perturbed_start_agrees_with_dop853():
    exp = experiment({"kind": "pd", "kp": 5.0, "kd": 0.5}, 2.0)
    start = np.add(_flat_start(exp), [0.02, -0.1, 0.03, 0.1])
    exp["plant"]["initial_state"] = start.tolist()
    loop = build(validate(exp))
    sol = solve_ivp(loop.rhs, (0.0, 2.0), loop.z0, method="DOP853", rtol=1e-12, atol=1e-13)
    r = simulate(exp)
    end = np.array([r[k][-1] for k in ("q_l", "dq_l", "q_r", "dq_r")])
    assert np.abs(end - sol.y[:4, -1]).max() < 1e-6
    assert np.abs(end - _flat_start(exp)).max() > 1e-3  # it did move


def _fd(y: np.ndarray, h: float) -> np.ndarray:
    """Five-point central difference, O(h^4): dy/dt at y[2:-2]."""
    return (-y[4:] + 8 * y[3:-1] - 8 * y[1:-3] + y[:-4]) / (12 * h)


@pytest.mark.parametrize(
    "net",
    [
        {"kind": "chebyshev", "order": 3},
        {"kind": "rbf", "nodes": 4, "centers": "spread", "width": 0.6},
    ],
)
def test_model_neural_stage_derivatives_are_known_plus_unknown_parts(net):
    """With a model error (a 30 % heavier link from t = 0) the known derivatives of X3d and X4d
    miss exactly the terms in delta = a - a_hat (the true link acceleration minus its
    estimate): dX3d/dt = dX3d_known - (k1 + k2) delta and dX4d/dt = dX4d_known
    + (c0 cos x1 - k1 k2 - 2 - k3 (k1 + k2)) delta; and de2/dt = e3 - k2 e2 - (1 + b0) e1
    + delta."""
    dt = 1e-4
    exp = experiment(
        {
            "kind": "model-neural",
            "approximator": net,
            "gains": {"k1": 1.5, "k2": 2.0, "k3": 2.5, "k4": 3.0},
        },
        0.6,
        record_every=1,
        dt=dt,
    )
    exp["uncertainty"] = {"parameters": {"mass": {"steps": [{"time": 0.0, "change": 0.3}]}}}
    r = simulate(exp)
    s = validate(exp)
    p = s.plant
    k1, k2, k3 = 1.5, 2.0, 2.5
    b0, c0 = p.stiffness / p.link_inertia, p.mass * p.gravity * p.com_distance / p.link_inertia
    x1, x3 = r["q_l"], r["q_r"]
    a = (-1.3 * p.mass * p.gravity * p.com_distance * np.sin(x1) - p.stiffness * (x1 - x3)) / (
        p.link_inertia
    )
    delta = (a - r["a_hat"])[2:-2]
    mid = slice(2, -2)
    assert np.abs(delta).max() > 1e-2  # the model error is felt
    checks = {
        "X3d": (r["dX3d_known"][mid] - (k1 + k2) * delta),
        "X4d": (
            r["dX4d_known"][mid] + (c0 * np.cos(x1[mid]) - k1 * k2 - 2 - k3 * (k1 + k2)) * delta
        ),
        "e2": (r["e3"] - k2 * r["e2"] - (1 + b0) * r["e1"])[mid] + delta,
    }
    for name, expected in checks.items():
        got = _fd(r[name], dt)
        scale = np.abs(expected).max()
        assert np.abs(got - expected).max() < 1e-6 * scale, name


def test_model_neural_learns_constant_disturbances_up_to_the_sigma_bias():
    """Constant link and motor torques are residuals the networks can learn. With
    sigma-modification the weights settle where phi e = sigma (1 + phi'phi) W, so the estimate
    keeps a bias: here it takes about 60 % of the motor residual, and the steady e4 is
    2.8 times smaller than with networks that do not adapt (Gamma -> 0)."""
    late = {}
    for gamma in (250.0, 1e-9):
        exp = experiment(
            {"kind": "model-neural", "adaptation": {"gamma": [gamma, gamma]}},
            20.0,
            record_every=100,
        )
        exp["uncertainty"] = {
            "disturbances": {
                "motor": {"steps": [{"time": 5.0, "value": 0.02}]},
                "link": {"steps": [{"time": 5.0, "value": 0.002}]},
            }
        }
        r = simulate(exp)
        late[gamma] = {
            k: r[k][r.time > 15].mean() for k in ("f1_true", "f1_hat", "f2_true", "f2_hat", "e4")
        }
    f = late[250.0]
    assert f["f1_true"] == pytest.approx(0.002 / 1.35e-3, rel=1e-9)  # d_link / D
    assert 0.5 * f["f2_true"] < f["f2_hat"] < f["f2_true"]
    assert 0 < f["f1_hat"] < f["f1_true"]
    assert abs(late[1e-9]["e4"]) > 2.5 * abs(f["e4"])


def energy(r, p) -> np.ndarray:
    D, J, mgl, k = p.link_inertia, p.motor_inertia, p.mass * p.gravity * p.com_distance, p.stiffness
    q, dq, th, dth = r["q_l"], r["dq_l"], r["q_r"], r["dq_r"]
    return 0.5 * D * dq**2 + 0.5 * J * dth**2 + mgl * (1 - np.cos(q)) + 0.5 * k * (q - th) ** 2


def test_free_response_conserves_energy_to_the_rk4_error():
    errs = []
    for dt in (2e-4, 1e-4):
        exp = experiment({"kind": "none"}, 5.0, {"initial_state": [0.3, 0.0, -0.1, 0.5]}, dt=dt)
        r = simulate(exp)
        assert r.ok and r.metrics["max_abs_tau"] == 0.0 and r.metrics["tau_variation"] == 0.0
        E = energy(r, validate(exp).plant)
        errs.append(np.abs(E - E[0]).max() / E[0])
    assert errs[1] < 1e-9
    assert errs[0] / errs[1] > 10  # shrinks like dt^4 (16x)


@pytest.mark.parametrize("kind", ["exact", "pd", "model-neural", "none"])
def test_every_kind_runs_through_the_command_line_and_its_trace(tmp_path, kind):
    import yaml
    from typer.testing import CliRunner

    from fjm_cli.cli.main import app
    from fjm_cli.io.trace import read_trace

    f = tmp_path / "e.yaml"
    f.write_text(yaml.safe_dump({"name": kind, **experiment({"kind": kind}, 0.5)}))
    out = tmp_path / "r"
    res = CliRunner().invoke(app, ["run", str(f), "--out", str(out)])
    assert res.exit_code == 0, res.output
    t = read_trace(out / "trace.h5")
    own = {n for n, _ in ctl.signals(build(validate(t.experiment)).ctrl)}
    assert own <= set(t.signals) and (kind == "none") == (not own)
    res = CliRunner().invoke(app, ["plot", str(out)])
    assert res.exit_code == 0, res.output
    assert (out / "fig4_tracking_error.png").exists()


def test_the_core_imports_no_shell_library():
    """Importing the compiled loop loads no pydantic, h5py, matplotlib, typer or rich, and no
    yaml beyond what numba itself imports."""
    code = (
        "import sys; import numba; before = set(sys.modules)\n"
        "import fjm_cli.loops.single_link, fjm_cli.controllers\n"
        "new = set(sys.modules) - before\n"
        "bad = [m for m in new if m.split('.')[0] in "
        "{'pydantic', 'yaml', 'h5py', 'matplotlib', 'typer', 'rich', 'fjm_cli.io.config'}]\n"
        "bad += [m for m in new if m in {'fjm_cli.io.config', 'fjm_cli.io.trace', 'fjm_cli.cli'}]\n"
        "print(sorted(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
