"""The compiled closed loop against scipy's solve_ivp, and the derivations of eq. (13), (18),
(24) by finite differences along simulated trajectories."""

import numpy as np
import pytest
from conftest import short
from scipy.integrate import solve_ivp

from fjm_cli.core import metrics as mt
from fjm_cli.core import reference as rf
from fjm_cli.core.integrator import rk4_step
from fjm_cli.io.config import validate
from fjm_cli.loops import single_link as cl
from fjm_cli.sim.simulation import build, simulate


def _run_loop(exp: dict, duration: float, dt: float) -> np.ndarray:
    loop = build(validate(short(exp, duration, dt=dt)))
    z = loop.z0.copy()
    n = round(duration / dt)
    rec = np.zeros((n + 1, len(loop.signals)))
    status, k = loop.run(z, 0, n, dt, n, duration, 1e6, rec, mt.new_accumulator())
    assert (status, k) == (0, n)
    return z


def test_rk4_loop_agrees_with_dop853(experiment):
    T = 3.0
    loop = build(validate(short(experiment, T)))
    sol = solve_ivp(loop.rhs, (0.0, T), loop.z0, method="DOP853", rtol=1e-11, atol=1e-12)
    assert sol.success
    z = _run_loop(experiment, T, 1e-4)
    scale = np.maximum(1.0, np.abs(sol.y[:, -1]))
    err = np.abs(z - sol.y[:, -1]) / scale
    assert err.max() < 1e-6, f"worst component {err.argmax()}: {err.max():.2e}"
    assert np.abs(z[:4] - sol.y[:4, -1]).max() < 1e-6  # plant states, absolute


def test_rk4_loop_converges_at_fourth_order(experiment):
    T = 0.5
    loop = build(validate(short(experiment, T)))
    ref = solve_ivp(loop.rhs, (0.0, T), loop.z0, method="DOP853", rtol=1e-13, atol=1e-14)
    dts = [4e-4, 2e-4, 1e-4]  # the asymptotic range: the adaptive states are fast
    errs = [np.linalg.norm(_run_loop(experiment, T, dt) - ref.y[:, -1]) for dt in dts]
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert slope == pytest.approx(4.0, abs=0.3), errs


def _fd(y: np.ndarray, h: float) -> np.ndarray:
    """Five-point central difference, O(h^4): dy/dt at y[2:-2]."""
    return (-y[4:] + 8 * y[3:-1] - 8 * y[1:-3] + y[:-4]) / (12 * h)


def test_virtual_control_derivatives_are_known_plus_unknown_parts(experiment):
    dt = 1e-4
    r = simulate(short(experiment, 1.5, dt=dt, record_every=1))
    s = r.signals
    ref = rf.sine(0.2, 1.0)
    k1 = r.experiment["controller"]["gains"]["k1"]
    rd = np.array([rf.evaluate(ref, t) for t in s["time"]])
    # (13): dx2d/dt = qd'' - k1 (x2 - qd'), entirely known
    x2d_dot = rd[:, 2] - k1 * (s["dq_l"] - rd[:, 1])
    # (18): dx3d/dt = Delta1 - Delta2;  (24): dx4d/dt = eps1 + eps2
    x3d_dot = s["Delta1"] - s["Delta2_true"]
    x4d_dot = s["eps1"] + s["eps2_true"]
    for name, analytic in (("x2d", x2d_dot), ("x3d", x3d_dot), ("x4d", x4d_dot)):
        fd = _fd(s[name], dt)
        a = analytic[2:-2]
        tol = 1e-5 * max(1.0, np.abs(a).max())
        assert np.abs(fd - a).max() < tol, name


def test_the_papers_printed_delta1_fails_the_same_check():
    """Eq. (18) as printed uses qd'' where qd''' belongs: the check above tells them apart."""
    dt = 1e-4
    from conftest import PAPER_CNN

    r = simulate(short(PAPER_CNN, 1.5, dt=dt, record_every=1))
    s = r.signals
    k = r.experiment["controller"]["gains"]
    rd = np.array([rf.evaluate(rf.sine(0.2, 1.0), t) for t in s["time"]])
    x2d_dot = rd[:, 2] - k["k1"] * (s["dq_l"] - rd[:, 1])
    printed = (
        rd[:, 2]
        - k["k1"] * (s["q_r"] - rd[:, 2])
        - k["k2"] * (s["q_r"] - x2d_dot)
        - s["dq_l"]
        + rd[:, 1]
    )
    fd = _fd(s["x3d"], dt)
    wrong = np.abs(fd - (printed - s["Delta2_true"])[2:-2]).max()
    right = np.abs(fd - (s["Delta1"] - s["Delta2_true"])[2:-2]).max()
    assert wrong > 100 * right


def test_error_dynamics_of_eq20_and_eq27(experiment):
    """de3/dt = -k3 e3 - e2 + e4 + Delta2 - Delta2_hat (20), and (27) with alpha = 1/J."""
    dt = 1e-4
    r = simulate(short(experiment, 1.0, dt=dt, record_every=1))
    s = r.signals
    g = r.experiment["controller"]["gains"]
    de3 = -g["k3"] * s["e3"] - s["e2"] + s["e4"] + s["Delta2_true"] - s["Delta2_hat"]
    np.testing.assert_allclose(_fd(s["e3"], dt), de3[2:-2], atol=1e-5 * np.abs(de3).max())
    alpha = 1.0 / r.experiment["plant"]["motor_inertia"]
    de4 = (
        s["E2bar_true"]
        - s["E2bar_hat"]
        + (alpha - s["alpha_hat"]) * s["tau"]
        - g["k4"] * s["e4"]
        - s["e3"]
    )
    np.testing.assert_allclose(_fd(s["e4"], dt), de4[2:-2], atol=1e-5 * np.abs(de4).max())


def test_metrics_use_every_step_and_match_the_trace():
    from conftest import PAPER_CNN

    r = simulate(short(PAPER_CNN, 2.0, record_every=1))
    s = r.signals
    m = mt.metrics_of_samples(s["time"], s["e1"], s["tau"], 1.0)
    for key in mt.METRIC_KEYS:
        assert r.metrics[key] == pytest.approx(m[key], rel=1e-12), key


def test_divergent_setting_is_a_result_not_an_exception():
    from conftest import PAPER_CNN

    r = simulate(short(PAPER_CNN, 5.0, dt=1e-2))
    assert r.status == "diverged"
    assert r.metrics["status"] == "diverged"
    assert 0 < r.metrics["diverged_at"] == r.t_end < 5.0
    assert all(r.metrics[k] is None for k in mt.METRIC_KEYS)
    assert np.all(np.isfinite(r["time"]))


def test_recorded_signals_have_the_expected_grid():
    from conftest import PAPER_CNN

    r = simulate(short(PAPER_CNN, 1.0, dt=1e-3, record_every=10))
    assert r["time"].shape == (101,)
    np.testing.assert_allclose(np.diff(r["time"]), 1e-2, rtol=1e-9)
    assert r["alpha_hat"][0] == 500.0 and r["W1_norm"][0] == 0.0


EVERY_FEATURE = {  # each branch of the loop: parameters, torques, noise, saturation, slew
    "parameters": {
        "stiffness": {
            "drift": {"amplitude": 0.3, "frequency": 0.5},
            "ramps": [{"start": 0.1, "stop": 0.3, "change": 0.1}],
        },
        "mass": {"steps": [{"time": 0.2, "change": 0.5}]},
    },
    "disturbances": {
        "link": {"sines": [{"amplitude": 0.005, "frequency": 2.0}]},
        "motor": {
            "steps": [{"time": 0.25, "value": 0.01}],
            "random": {"std": 0.01, "bandwidth": 20.0, "seed": 7},
        },
    },
    "noise": {"std": [1e-4, 1e-3, 1e-4, 1e-3], "seed": 3},
    "actuator": {"max_torque": 0.1, "max_rate": 2.0},
}


@pytest.fixture(scope="module")
def run_steps_with_nrt():
    """The loop's source compiled with numba's default memory management (not cached)."""
    from numba import njit

    return njit(error_model="numpy")(cl.run_steps.py_func)


ROBUST = {"controller": {"kind": "model-neural", "adaptive_inertia": {"gain": 1.0}}}


@pytest.mark.parametrize("unc", [{}, EVERY_FEATURE], ids=["nominal", "every-feature"])
@pytest.mark.parametrize("ctrl", [None, ROBUST], ids=["paper", "model-neural"])
def test_loop_without_nrt_is_bit_identical_to_the_loop_with_nrt(
    experiment, unc, ctrl, run_steps_with_nrt
):
    """run_steps is compiled without reference counting (fjm_cli.core.jit.jit_loop); the same
    source compiled with numba's default memory management must give the same bits."""
    from fjm_cli.core.jit import _HAS_NRT_OPTION

    assert cl.run_steps.targetoptions.get("_nrt") is (False if _HAS_NRT_OPTION else None)
    if ctrl is not None:
        net = experiment["controller"]["approximator"]
        experiment = {**experiment, "controller": {**ctrl["controller"], "approximator": net}}
    exp = validate({**short(experiment, 0.4, record_every=7), "uncertainty": unc})
    s = exp.simulation
    outs = []
    for fn in (cl.run_steps, run_steps_with_nrt):
        loop = build(exp)
        z = loop.z0.copy()
        rec = np.full((s.n_steps // 7 + 1, len(loop.signals)), np.nan)
        acc = mt.new_accumulator()
        status = loop.run(
            z, 0, s.n_steps, s.dt, 7, s.steady_state_from, s.divergence_bound, rec, acc, steps=fn
        )
        outs.append((status, z, rec, acc))
    (st_a, z_a, rec_a, acc_a), (st_b, z_b, rec_b, acc_b) = outs
    assert st_a == st_b == (0, s.n_steps)
    np.testing.assert_array_equal(z_a, z_b)
    np.testing.assert_array_equal(rec_a, rec_b)
    np.testing.assert_array_equal(acc_a, acc_b)
    assert np.isfinite(rec_a).all()  # every row was written


def test_compiled_loop_is_the_generic_rk4_step_of_the_rhs(experiment):
    """run_steps (stages written inline) against integrator.rk4_step on LoopSystem.rhs: the same
    method, so they differ by rounding only."""
    exp = validate(short(experiment, 0.02))
    loop = build(exp)
    dt, n = exp.simulation.dt, exp.simulation.n_steps
    y = loop.z0.copy()
    for k in range(n):
        y = rk4_step(loop.rhs, k * dt, y, dt)
    z = _run_loop(experiment, 0.02, dt)
    np.testing.assert_allclose(z, y, rtol=1e-12, atol=1e-12)
    assert np.abs(z - loop.z0).max() > 1e-3  # the weights did move


def test_chunked_run_records_the_same_rows_as_one_chunk(monkeypatch):
    """simulate() runs the loop in chunks (for progress); a record interval that does not divide
    the chunk length must not shift or drop rows."""
    from fjm_cli.sim import simulation as sm

    exp = {"simulation": {"duration": 0.5, "steady_state_from": 0.25, "record_every": 7}}
    monkeypatch.setattr(sm, "CHUNK_STEPS", 1000)
    a = simulate(exp)
    monkeypatch.setattr(sm, "CHUNK_STEPS", 10**9)
    b = simulate(exp)
    assert a.metrics == b.metrics
    for k in a.signals:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    np.testing.assert_allclose(np.diff(a["time"]), 7e-4, rtol=1e-9)
