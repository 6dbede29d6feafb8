"""Time-varying parameters, disturbances, noise and actuator limits: closed forms, seeds,
statistics, the nominal bit-for-bit identity, and the bad specs."""

from __future__ import annotations

import copy
import itertools
import math

import numpy as np
import pytest
from conftest import LIU_RBF, PAPER_CNN, short
from scipy.integrate import solve_ivp

from fjm_cli.io.config import ExperimentError, validate
from fjm_cli.plants.single_link import PlantParams
from fjm_cli.plants.uncertainty import plant_at, torques_at
from fjm_cli.sim import uncertainty as unc
from fjm_cli.sim.simulation import build, simulate

P0 = PlantParams(1.35e-3, 0.216, 0.2, 0.02, 9.8, 7.47)


def with_unc(exp: dict, u: dict, duration: float = 2.0, **sim) -> dict:
    out = short(exp, duration, **sim)
    out["uncertainty"] = copy.deepcopy(u)
    return out


def test_empty_uncertainty_is_the_nominal_run_bit_for_bit(experiment):
    a = simulate(short(experiment, 2.0))
    b = simulate(with_unc(experiment, {}))
    c = simulate(with_unc(experiment, {"parameters": {}, "disturbances": {}}))
    for r in (b, c):
        assert r.metrics == a.metrics
        for k in a.signals:
            np.testing.assert_array_equal(r.signals[k], a.signals[k], err_msg=k)


def test_parameter_schedules_match_their_closed_forms():
    exp = validate(
        {
            "uncertainty": {
                "parameters": {
                    "stiffness": {
                        "drift": {"amplitude": 0.3, "frequency": 0.5, "phase": 0.2},
                        "ramps": [{"start": 2.0, "stop": 6.0, "change": -0.1}],
                    },
                    "mass": {"steps": [{"time": 10.0, "change": 0.5}]},
                }
            }
        }
    )
    terms = unc.param_terms(exp.uncertainty.parameters)
    for t in np.linspace(0.0, 20.0, 41):
        p = plant_at(t, t, P0, terms)
        ramp = -0.1 * min(1.0, max(0.0, (t - 2.0) / 4.0))
        assert p.stiffness == pytest.approx(7.47 * (1 + 0.3 * math.sin(0.5 * t + 0.2) + ramp))
        assert p.mass == pytest.approx(0.2 * (1.5 if t >= 10.0 else 1.0))
        assert p.link_inertia == P0.link_inertia and p.gravity == P0.gravity
    # a step is judged at the step's start time: it lands on a step boundary
    assert plant_at(10.00005, 9.9999, P0, terms).mass == 0.2


def test_torque_schedules_match_their_closed_forms():
    exp = validate(
        {
            "uncertainty": {
                "disturbances": {
                    "link": {"sines": [{"amplitude": 0.01, "frequency": 2.0, "phase": 0.5}]},
                    "motor": {"steps": [{"time": 3.0, "value": -0.02}]},
                }
            }
        }
    )
    terms = unc.torque_terms(exp)
    for t in np.linspace(0.0, 6.0, 25):
        dl, dm = torques_at(t, t, terms)
        assert dl == pytest.approx(0.01 * math.sin(2.0 * t + 0.5))
        assert dm == (-0.02 if t >= 3.0 else 0.0)


def test_traces_record_the_true_parameters_and_the_step_lands_on_a_boundary():
    r = simulate(
        with_unc(
            PAPER_CNN,
            {"parameters": {"mass": {"steps": [{"time": 0.50005, "change": 0.5}]}}},
            1.0,
            dt=1e-4,
            record_every=1,
        )
    )
    t, mass = r["time"], r["mass"]
    first = np.argmax(mass > 0.2)
    assert t[first] == pytest.approx(0.5001) and mass[first] == pytest.approx(0.3)
    assert np.all(mass[:first] == 0.2)


def test_time_varying_plant_agrees_with_dop853():
    """Smooth variations (drift, ramp, sine torque) under RK4 against a tight reference."""
    u = {
        "parameters": {
            "stiffness": {"drift": {"amplitude": 0.3, "frequency": 3.0}},
            "link_inertia": {"ramps": [{"start": 0.2, "stop": 0.8, "change": 0.2}]},
        },
        "disturbances": {"link": {"sines": [{"amplitude": 0.002, "frequency": 5.0}]}},
    }
    exp = validate(with_unc(PAPER_CNN, u, 1.0))
    loop = build(exp)
    sol = solve_ivp(
        loop.rhs, (0.0, 1.0), loop.z0, method="DOP853", rtol=1e-11, atol=1e-12, max_step=0.01
    )
    r = simulate(exp)
    assert abs(r["q_l"][-1] - sol.y[0, -1]) < 1e-6
    assert abs(r["dq_r"][-1] - sol.y[3, -1]) < 1e-5


def test_noise_is_reproducible_and_has_the_right_statistics():
    u = {"noise": {"std": [1e-3, 2e-3, 0.0, 5e-3], "seed": 11}}
    exp = validate(with_unc(PAPER_CNN, u, 5.0))
    held = unc.held_signals(exp)
    n = held.shape[0]
    assert n == exp.simulation.n_steps + 1
    np.testing.assert_array_equal(held, unc.held_signals(exp))
    for i, std in enumerate([1e-3, 2e-3, 0.0, 5e-3]):
        col = held[:, i]
        if std == 0:
            assert np.all(col == 0)
            continue
        assert abs(col.mean()) < 5 * std / math.sqrt(n)
        assert abs(col.std() / std - 1) < 5 / math.sqrt(2 * n)
    other = validate(with_unc(PAPER_CNN, {"noise": {"std": [1e-3] * 4, "seed": 12}}, 5.0))
    assert not np.array_equal(unc.held_signals(other)[:, 0], held[:, 0])
    # the controller sees the noisy state, the plant the true one
    r = simulate(with_unc(PAPER_CNN, u, 1.0, record_every=1))
    np.testing.assert_allclose(r["q_l_meas"] - r["q_l"], held[: r["q_l"].size, 0], atol=1e-15)


def test_band_limited_torque_is_stationary_with_the_right_correlation():
    dt, bw, std = 1e-3, 20.0, 0.5
    x = unc.band_limited(400_000, std, bw, dt, seed=5)
    assert abs(x.std() / std - 1) < 0.03
    lag = round(1 / (bw * dt))  # one time constant
    rho = np.corrcoef(x[:-lag], x[lag:])[0, 1]
    assert rho == pytest.approx(math.exp(-1), abs=0.03)


def test_saturation_and_rate_limit_hold_in_the_trace():
    u = {"actuator": {"max_torque": 0.05}}
    r = simulate(with_unc(PAPER_CNN, u, 2.0, record_every=1))
    assert np.abs(r["tau"]).max() <= 0.05 + 1e-15
    assert np.abs(r["tau_cmd"]).max() > 0.05  # it did bind
    u = {"actuator": {"max_torque": 0.2, "max_rate": 0.5}}
    dt = 1e-4
    r = simulate(with_unc(PAPER_CNN, u, 2.0, dt=dt, record_every=1))
    slew = np.abs(np.diff(r["tau"])) / dt
    assert slew.max() <= 0.5 * (1 + 1e-9)
    assert np.abs(np.diff(r["tau_cmd"]) / dt).max() > 0.5
    assert abs(r["tau"][0]) <= 0.5 * dt * (1 + 1e-9)  # the actuator starts from rest


def test_metrics_use_the_true_link_and_the_applied_torque():
    u = {"noise": {"std": [1e-3, 0, 0, 0], "seed": 1}, "actuator": {"max_torque": 0.05}}
    r = simulate(with_unc(PAPER_CNN, u, 1.0, record_every=1))
    np.testing.assert_allclose(r["e1"], r["q_l"] - r["q_ld"], atol=1e-15)
    assert r.metrics["max_abs_tau"] <= 0.05


def test_uncertain_runs_are_deterministic(experiment):
    u = {
        "noise": {"std": [1e-4] * 4, "seed": 2},
        "disturbances": {"motor": {"random": {"std": 0.01, "seed": 4}}},
    }
    a = simulate(with_unc(experiment, u))
    b = simulate(with_unc(experiment, u))
    assert a.metrics == b.metrics


BAD = [
    ({"noise": {"std": [-1e-3, 0, 0, 0]}}, "uncertainty.noise.std[0]"),
    (
        {"parameters": {"mass": {"steps": [{"time": 99.0, "change": 0.5}]}}},
        "uncertainty.parameters.mass.steps[0].time",
    ),
    (
        {"parameters": {"stiffness": {"drift": {"amplitude": 1.2}}}},
        "uncertainty.parameters.stiffness",
    ),
    (
        {
            "parameters": {
                "stiffness": {"drift": {"amplitude": 0.5}, "steps": [{"time": 1.0, "change": -0.6}]}
            }
        },
        "uncertainty.parameters.stiffness",
    ),
    (
        {"disturbances": {"link": {"steps": [{"time": 50.0, "value": 1.0}]}}},
        "uncertainty.disturbances.link.steps[0].time",
    ),
    ({"actuator": {"max_torque": 0.0}}, "uncertainty.actuator.max_torque"),
    ({"parameters": {"gravity": {"drift": {"amplitude": 0.1}}}}, "uncertainty.parameters.gravity"),
]


@pytest.mark.parametrize(("u", "field"), BAD)
def test_bad_uncertainty_specs_name_the_field(u, field):
    with pytest.raises(ExperimentError, match=field.replace("[", r"\[").replace("]", r"\]")):
        validate(with_unc(LIU_RBF, u, 2.0))


def test_bad_uncertainty_exits_2_on_the_command_line(tmp_path):
    import yaml
    from typer.testing import CliRunner

    from fjm_cli.cli.main import app

    src = tmp_path / "bad.yaml"
    src.write_text(yaml.safe_dump(with_unc(PAPER_CNN, {"noise": {"std": [-1, 0, 0, 0]}})))
    r = CliRunner().invoke(app, ["run", str(src), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "uncertainty.noise.std" in r.output
    assert not (tmp_path / "o").exists()


def test_streamed_random_signals_are_the_held_signals_chunk_by_chunk():
    """simulate() draws the per-step random signals chunk by chunk (memory bounded whatever
    the duration); they are held_signals() to the last bit, whatever the chunks."""
    exp = validate(
        with_unc(
            short(PAPER_CNN, 1.0),
            {
                "noise": {"std": [1e-4, 1e-3, 1e-4, 1e-3], "seed": 3},
                "disturbances": {
                    "motor": {"random": {"std": 0.01, "bandwidth": 20.0, "seed": 7}},
                    "link": {"random": {"std": 0.002, "seed": 2}},
                },
            },
        )
    )
    full = unc.held_signals(exp)
    stream = unc.HeldStream(exp)
    bounds = [0, 1, 2, 777, 5000, exp.simulation.n_steps + 1]
    got = np.vstack([stream.rows(a, b - 1) for a, b in itertools.pairwise(bounds)])
    np.testing.assert_array_equal(got, full)
    with pytest.raises(ValueError, match="out of order"):
        unc.HeldStream(exp).rows(5, 10)
    # the streamed run equals the loop on the whole array
    from fjm_cli.core import metrics as mt
    from fjm_cli.sim.simulation import build

    loop = build(exp)
    z, n = loop.z0.copy(), exp.simulation.n_steps
    rec = np.zeros((n + 1, len(loop.signals)))
    acc = mt.new_accumulator()
    assert loop.run(z, 0, n, exp.simulation.dt, n, 0.5, 1e6, rec, acc) == (0, n)
    loop.observe(n, n * exp.simulation.dt, exp.simulation.dt, z, n, 0.5, rec, acc)
    assert simulate(exp, record=False).metrics["itae"] == mt.finalize(acc)["itae"]
