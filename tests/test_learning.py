"""Networks that learn (``configs/learning/``): the prediction-error targets, the least-squares
update with regularised forgetting, the disturbance observer and frozen weights, each against
what the mathematics says, and every new field through the command line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from fjm_cli.cli.main import app
from fjm_cli.io.config import load_experiment, read_raw
from fjm_cli.io.trace import read_trace

ROOT = Path(__file__).resolve().parents[1]
CNN = ROOT / "configs" / "learning" / "cnn.yaml"
D, J = 1.35e-3, 0.216  # the shipped plant's link and motor inertias


def run(tmp_path: Path, config: Path | dict, *sets: str, name: str = "r"):
    """``fjm run`` as a user types it; returns the trace."""
    if isinstance(config, dict):
        f = tmp_path / f"{name}.yaml"
        f.write_text(yaml.safe_dump(config))
        config = f
    out = tmp_path / name
    args = ["run", str(config), "--out", str(out)]
    for s in sets:
        args += ["--set", s]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    return read_trace(out / "trace.h5")


def short(duration: float, every: int = 1) -> list[str]:
    return [
        f"simulation.duration={duration}",
        "simulation.steady_state_from=0.0",
        f"simulation.record_every={every}",
    ]


def first_order(u: np.ndarray, lam: float, dt: float) -> np.ndarray:
    """lam / (s + lam) applied to samples u (zero initial state), by the trapezoidal rule."""
    y = np.zeros_like(u)
    a = lam * dt / 2
    for k in range(1, len(u)):
        y[k] = ((1 - a) * y[k - 1] + a * (u[k] + u[k - 1])) / (1 + a)
    return y


def test_the_targets_are_the_filtered_residuals(tmp_path):
    """y1 = lam (x2 - z2) - Af is the true link residual d1 through lam / (s + lam), and y2 the
    motor residual d2, along a closed-loop trajectory with inertia error and friction: the
    difference is the integration error (it falls 4x when dt halves, the trapezoid's order)."""
    sets = [
        *short(2.0),
        "uncertainty.parameters.motor_inertia.steps=[{time: 0.0, change: 0.4}]",
        "uncertainty.parameters.link_inertia.steps=[{time: 0.0, change: -0.3}]",
        "uncertainty.friction.link={viscous: 0.002, coulomb: 0.002, velocity: 0.1}",
        "uncertainty.friction.motor={viscous: 0.02, coulomb: 0.01, velocity: 0.1}",
    ]
    errors = []
    for dt in (2e-4, 1e-4):
        t = run(tmp_path, CNN, *sets, f"simulation.dt={dt}", name=f"dt{dt}")
        d1 = np.asarray(t["f1_true"])
        d2 = np.asarray(t["f2_true"]) / (7.47 / D)  # e4's units -> a motor acceleration
        f1, f2 = first_order(d1, 20.0, dt), first_order(d2, 20.0, dt)
        assert np.abs(f1).max() > 1.0 and np.abs(f2).max() > 0.01  # there is a residual
        e1 = np.abs(t["y1"] - f1).max() / np.abs(f1).max()
        e2 = np.abs(t["y2"] - f2).max() / np.abs(f2).max()
        errors.append((e1, e2))
    assert errors[1][0] < 1e-4 and errors[1][1] < 1e-4, errors
    assert errors[0][0] / errors[1][0] > 3.0, errors


def test_weights_converge_to_an_exact_residual(tmp_path):
    """With residuals that are exactly W*' phi (constant torques on the link and on the motor:
    W* = (d_link / D, 0, 0) and (d_motor / J, 0, 0) in the basis 1, T1(u0), T1(u1)) and a
    persistently exciting sine, both networks reach W*: |W| = |W*| and W' phi = W*' phi."""
    d_link, d_motor = 0.003, 0.02
    t = run(
        tmp_path, CNN, *short(20.0, 10),
        "controller.approximator.order=1", "controller.coulomb_terms=0",
        f"uncertainty.disturbances.link.steps=[{{time: 0.0, value: {d_link}}}]",
        f"uncertainty.disturbances.motor.steps=[{{time: 0.0, value: {d_motor}}}]",
    )  # fmt: skip
    late = t["time"] >= 15.0
    w1, w2 = d_link / D, d_motor / J
    np.testing.assert_allclose(t["W1_norm"][late], w1, rtol=1e-6)
    np.testing.assert_allclose(t["W2_norm"][late], w2, rtol=1e-6)
    np.testing.assert_allclose(t["f1_net"][late], w1, rtol=1e-6)
    np.testing.assert_allclose(t["f2_net"][late] / (7.47 / D), w2, rtol=1e-6)
    assert np.abs(t["e1"][late]).max() < 1e-6  # and the error is gone with the residual


def test_the_covariance_stays_symmetric_positive_definite_and_below_p0():
    """P1, P2 along a 10 s closed loop under the combined model error: symmetric to the bit,
    eigenvalues in (0, p0]."""
    from fjm_cli.controllers import model_neural as mn
    from fjm_cli.core import metrics as mt
    from fjm_cli.sim.simulation import build

    exp = load_experiment(
        CNN,
        ["simulation.duration=10.0", "simulation.steady_state_from=0.0"],
        [ROOT / "configs/scenarios/model-error.yaml"],
    )
    loop = build(exp)
    c = loop.ctrl
    assert c.learning == mn.PREDICTION_ERROR
    nb, p0 = c.nb, c.p0
    z = loop.z0.copy()
    buf = np.full((4, 200), np.nan)
    acc = mt.new_accumulator()
    lowest = np.inf
    for k in range(0, 100_000, 5_000):
        status, _ = loop.run(z, k, k + 5_000, 1e-4, 10**9, 0.0, 1e6, buf, acc)
        assert status == 0
        for i in range(2):
            start = c.o_pe + 4 + nb + i * nb * nb
            P = z[start : start + nb * nb].reshape(nb, nb)
            assert np.array_equal(P, P.T)
            eig = np.linalg.eigvalsh(P)
            assert eig.max() <= p0 * (1 + 1e-12), eig.max()
            lowest = min(lowest, eig.min())
    assert lowest > 0.0
    assert lowest < 0.5 * p0  # the data did shrink it: the check is not vacuous


def test_the_least_squares_rates_are_the_formula():
    """``prediction_error_rates`` at a random state with random symmetric positive definite
    P1, P2 against the formulas written with numpy: dW_i = -P_i phif eps_i / m^2,
    dP_i = beta (P_i - P_i^2 / p0) - P_i phif phif' P_i / m^2 (the compiled law computes P's
    upper triangle and mirrors it)."""
    from fjm_cli.controllers import model_neural as mn
    from fjm_cli.sim.simulation import build

    loop = build(load_experiment(CNN, short(0.1)))
    c = loop.ctrl
    nb, o = c.nb, c.o_pe
    rng = np.random.default_rng(3)
    z = loop.z0.copy()
    z[4 : 4 + 2 * nb] = rng.normal(size=2 * nb)  # W1, W2
    z[o : o + 4 + nb] = rng.normal(size=4 + nb)  # z2, Af, z4, Bf, phif
    Ps = []
    for i in range(2):
        M = rng.normal(size=(nb, nb))
        P = M @ M.T + 0.1 * np.eye(nb)
        Ps.append(P)
        start = o + 4 + nb + i * nb * nb
        z[start : start + nb * nb] = P.ravel()
    xm = z[:4] + rng.normal(scale=0.1, size=4)
    r = (0.1, 0.2, -0.1, 0.05, 0.3)
    law = mn.model_neural_law(c, z, xm, r)
    dz = np.zeros_like(z)
    mn.prediction_error_rates(c, z, dz, xm, law)
    y = mn.learning_targets(c, z, xm, law)
    phif = z[o + 4 : o + 4 + nb]
    m2 = 1.0 + phif @ phif
    for i in range(2):
        W, P = z[4 + i * nb : 4 + (i + 1) * nb], Ps[i]
        g = P @ phif
        eps = W @ phif - y[i]
        np.testing.assert_allclose(dz[4 + i * nb : 4 + (i + 1) * nb], -g * eps / m2, rtol=1e-12)
        dP = c.beta * (P - P @ P / c.p0) - np.outer(g, g) / m2
        start = o + 4 + nb + i * nb * nb
        got = dz[start : start + nb * nb].reshape(nb, nb)
        np.testing.assert_allclose(got, dP, rtol=1e-12, atol=1e-12 * np.abs(dP).max())
        assert np.array_equal(got, got.T)


def test_the_observer_removes_a_constant_disturbance_with_its_time_constant(tmp_path):
    """The observer alone (networks frozen at zero), constant torques from t = 0: its estimates
    are d (1 - exp(-lo t)) in closed form (to the integration error), and the tracking error
    then decays with the nominal closed loop."""
    d_link, d_motor, lo = 0.003, 0.02, 20.0
    t = run(
        tmp_path, ROOT / "configs/learning/dob.yaml", *short(3.0),
        f"uncertainty.disturbances.link.steps=[{{time: 0.0, value: {d_link}}}]",
        f"uncertainty.disturbances.motor.steps=[{{time: 0.0, value: {d_motor}}}]",
    )  # fmt: skip
    s = np.asarray(t["time"])
    np.testing.assert_allclose(t["dob1"], d_link / D * (1 - np.exp(-lo * s)), atol=1e-9)
    np.testing.assert_allclose(t["dob2"], d_motor / J * (1 - np.exp(-lo * s)), atol=1e-9)
    assert np.all(t["W1_norm"] == 0.0)
    e1 = np.abs(t["e1"])
    assert e1[s >= 2.5].max() < 0.01 * e1.max()  # the error decays with the closed loop


@pytest.mark.parametrize(
    ("config", "names"),
    [
        ("configs/learning/cnn.yaml", ("W1_norm", "W2_norm")),
        ("configs/robust/cnn.yaml", ("W1_norm", "W2_norm")),
        ("configs/paper/cnn.yaml", ("W1_norm", "W2_norm", "W3_norm")),
        ("configs/chain/2link-model-neural.yaml", ("W1_norm", "W2_norm")),
        ("configs/chain/2link-neural.yaml", ("W1_norm", "W2_norm", "W3_norm")),
    ],
)
def test_frozen_weights_keep_their_initial_values_to_the_bit(tmp_path, config, names):
    """``controller.adaptation.frozen: true``: the weights stay at W(0) = 0 to the bit over the
    run, where the same controller unfrozen moves them; the rest still runs (the paper's
    alpha_hat still adapts)."""
    path = ROOT / config
    sets = [*short(2.0, 10), "uncertainty.disturbances.link.steps=[{time: 0.0, value: 0.003}]"]
    moving = run(tmp_path, path, *sets, name="moving")
    frozen = run(tmp_path, path, *sets, "controller.adaptation.frozen=true", name="frozen")
    for n in names:
        assert np.all(frozen[n] == 0.0), n
        assert np.abs(moving[n]).max() > 0.0, n
    if "alpha_hat" in frozen.signals:
        assert np.ptp(frozen["alpha_hat"]) > 0.0


def test_a_frozen_paper_point_is_not_batched():
    from fjm_cli.sim.batch import batch_key

    paper = ROOT / "configs/paper/cnn.yaml"
    assert batch_key(load_experiment(paper, [], [])) is not None
    assert batch_key(load_experiment(paper, ["controller.adaptation.frozen=true"], [])) is None


def test_the_shipped_configurations_learn_one_setting_for_every_case():
    """configs/learning/: model-neural, one file per controller, nothing per case."""
    for name in ("cnn", "rbf", "dob", "cnn-dob"):
        raw = read_raw(ROOT / "configs/learning" / f"{name}.yaml")
        assert raw["controller"]["kind"] == "model-neural"
        assert "uncertainty" not in raw
        load_experiment(ROOT / "configs/learning" / f"{name}.yaml", [], [])


@pytest.mark.parametrize(
    ("field", "reason"),
    [
        ("controller.observer.bandwidth=-1", "greater than 0"),
        ("controller.adaptation.bandwidth=0", "greater than 0"),
        ("controller.adaptation.beta=-0.5", "greater than or equal to 0"),
        ("controller.adaptation.p0=0", "greater than 0"),
        ("controller.adaptation.p0=-3", "greater than 0"),
        ("controller.adaptation.law=gradient", "tracking"),
        ("controller.network_inputs=measured", "state"),
        ("controller.coulomb_terms=9", "less than or equal to 8"),
        ("controller.adaptation.frozen=maybe", "bool"),
    ],
)
def test_bad_learning_fields_are_one_line_and_exit_2(tmp_path, field, reason):
    res = CliRunner().invoke(app, ["run", str(CNN), "--out", str(tmp_path / "r"), "--set", field])
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.output, res.output
    assert field.split("=")[0] in lines[0] and reason in lines[0], lines[0]
    assert not (tmp_path / "r").exists()


def test_the_chain_refuses_what_runs_on_the_single_link_only(tmp_path):
    chain = ROOT / "configs/chain/2link-model-neural.yaml"
    for field in ("controller.adaptation.law=prediction-error", "controller.observer={}",
                  "controller.network_inputs=reference"):  # fmt: skip
        res = CliRunner().invoke(
            app, ["run", str(chain), "--out", str(tmp_path / "r"), "--set", field]
        )
        assert res.exit_code == 2, res.output
        assert "single link only" in res.output and len(res.output.strip().splitlines()) == 1
