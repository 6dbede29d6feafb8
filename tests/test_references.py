"""Point-to-point and recorded-trajectory references: boundary conditions, derivative
identities by finite differences, the CSV checks, the step metrics, and the paper's loop
tracking a move through the CLI; and the tracking-error bound that makes a spinning link a
diverged run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from fjm_cli.cli.main import app
from fjm_cli.core import reference as rf
from fjm_cli.io import trajectory as tj


def fjm(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def derivs(ref: rf.Reference, t: float) -> np.ndarray:
    return np.array(rf.evaluate(ref, t))


def fd_identities(ref: rf.Reference, ts, h: float = 2e-3, last_order: int = 2) -> None:
    """d^(j+1) is the derivative of d^j, j = 0..3: the central difference's error falls by
    4 when h halves (second order), down to the rounding floor. A degree-5 spline's 4th
    derivative has kinks at the knots, so there the last check is of first order."""
    for t in ts:
        d = derivs(ref, t)
        errs = []
        for step in (h, h / 2):
            lo, hi = derivs(ref, t - step), derivs(ref, t + step)
            errs.append(np.abs((hi[:4] - lo[:4]) / (2 * step) - d[1:]))
        floor = 1e-8 * (1 + np.abs(d[1:]))
        ratio = np.array([3.5, 3.5, 3.5, 3.5 if last_order == 2 else 1.8])
        ok = (errs[1] <= errs[0] / ratio) | (errs[1] <= floor)
        assert ok.all(), (t, errs)


def test_a_move_meets_its_boundary_conditions_and_its_derivatives_are_exact():
    q0, q1, T, dwell, t0 = -0.1, 0.4, 1.5, 0.7, 0.3
    ref = rf.piecewise(tj.move_rows(q0, q1, T, dwell, t0, repeat=3))
    for t, q in [
        (0.0, q0),
        (t0, q0),
        (t0 + T, q1),
        (t0 + T + dwell, q1),
        (t0 + 2 * T + dwell, q0),
        (t0 + 3 * T + 2 * dwell, q1),
        (50.0, q1),
    ]:
        d = derivs(ref, t)
        assert d[0] == pytest.approx(q, abs=1e-12)
        assert np.abs(d[1:]) == pytest.approx(np.zeros(4), abs=1e-9), t  # 1st-4th vanish
    for t in (t0 + T, t0 + 2 * T + dwell):  # C^4 across the joints of the pieces
        assert derivs(ref, t - 1e-9) == pytest.approx(derivs(ref, t + 1e-9), abs=1e-6)
    mid = derivs(ref, t0 + T / 2)
    assert mid[0] == pytest.approx((q0 + q1) / 2, abs=1e-15)  # symmetric about its middle
    assert mid[1] == pytest.approx((q1 - q0) * 315 / 128 / T, rel=1e-12)  # s'(1/2) = 315/128
    fd_identities(ref, np.linspace(t0 + 0.01, t0 + 3 * T + 2 * dwell - 0.01, 37))
    # monotone: no overshoot in the reference itself
    q = np.array([derivs(ref, t)[0] for t in np.linspace(t0, t0 + T, 400)])
    assert np.all(np.diff(q) >= -1e-15)


def test_the_spline_interpolates_its_samples_and_its_derivatives_are_consistent(tmp_path):
    t = np.linspace(0.0, 6.0, 241)
    q = 0.3 * np.sin(1.3 * t) + 0.05 * t
    ref = rf.piecewise(tj.spline_rows(t, q, 0.0))
    got = np.array([derivs(ref, x)[0] for x in t])
    assert got == pytest.approx(q, abs=1e-12)  # s = 0 interpolates
    fd_identities(ref, np.linspace(0.05, 5.95, 41), h=1e-3, last_order=1)
    for x in np.linspace(1.0, 5.0, 9):  # the 4th derivative follows the function's
        d4 = 0.3 * 1.3**4 * np.sin(1.3 * x)
        assert derivs(ref, x)[4] == pytest.approx(d4, abs=2e-2)
    noisy = q + np.random.default_rng(0).normal(0, 1e-3, q.size)
    smooth = rf.piecewise(tj.spline_rows(t, noisy, smoothing=q.size * 1e-6))
    fit = np.array([derivs(smooth, x)[0] for x in t])
    assert np.sqrt(np.mean((fit - noisy) ** 2)) <= 1.1e-3  # s bounds the squared residuals


@pytest.mark.parametrize(
    ("rows", "words"),
    [
        ("time,angle\n" + "".join(f"{i * 0.5},{i * 0.01}\n" for i in range(5)), "at least 12"),
        ("".join(f"{i * 0.5},{0.01}\n" for i in range(12)) + "5.0,0.0\n", "does not increase"),
        ("".join(f"{i * 0.5},{'nan' if i == 4 else 0.01}\n" for i in range(30)), "NaN"),
        ("".join(f"{i * 0.5},x\n" for i in range(30)), "not numbers"),
        ("".join(f"{i * 0.1},0.0\n" for i in range(30)), "must cover the run"),
    ],
    ids=["short", "not-increasing", "nan", "text", "too-brief"],
)
def test_a_bad_trajectory_file_is_one_line(tmp_path, rows, words):
    (tmp_path / "q.csv").write_text(rows)
    exp = tmp_path / "exp.yaml"
    exp.write_text(
        "reference: {kind: trajectory, file: q.csv}\nsimulation: {duration: 10.0, "
        "steady_state_from: 5.0}\n"
    )
    res = fjm("validate", exp)
    assert res.exit_code == 2, res.output
    line = res.output.strip().splitlines()[0]  # complete on its own
    assert line.startswith(f"error: {exp}: reference") and "q.csv" in line and words in line


def test_a_recorded_trajectory_runs_and_an_edited_file_is_a_new_experiment(tmp_path):
    t = np.linspace(0.0, 4.0, 401)
    csv = "time [s],q [rad]\n" + "".join(f"{float(a)!r},{float(0.2 * np.sin(a))!r}\n" for a in t)
    (tmp_path / "q.csv").write_text(csv)
    exp = tmp_path / "exp.yaml"
    exp.write_text(
        "name: rec\nreference: {kind: trajectory, file: q.csv}\ncontroller: "
        "{kind: pd}\nsimulation: {duration: 3.0, steady_state_from: 1.0}\n"
    )
    sine = fjm(
        "run",
        "baselines/pd",
        "--set",
        "simulation.duration=3.0",
        "--set",
        "simulation.steady_state_from=1.0",
        "--out",
        tmp_path / "sine",
        "--json",
    )
    rec = fjm("run", exp, "--out", tmp_path / "rec", "--json")
    assert sine.exit_code == 0 and rec.exit_code == 0, rec.output
    a, b = (json.loads(r.stdout)["metrics"] for r in (sine, rec))
    # the spline of sampled 0.2 sin t is the sine to ~1e-9: the same tracking, nearly
    assert b["itae"] == pytest.approx(a["itae"], rel=1e-3)
    first = json.loads(rec.stdout)["folder"]
    (tmp_path / "q.csv").write_text(
        "time [s],q [rad]\n" + "".join(f"{float(a)!r},{float(0.25 * np.sin(a))!r}\n" for a in t)
    )
    again = fjm("run", exp, "--json")
    assert again.exit_code == 0 and json.loads(again.stdout)["folder"] != first


def test_the_paper_loop_tracks_a_move_through_the_cli_with_step_metrics(tmp_path):
    move = "reference={kind: point-to-point, target: 0.2, move_time: 2.0, dwell: 3.0, repeat: 2}"
    sim = ["--set", "simulation.duration=10.0", "--set", "simulation.steady_state_from=5.0"]

    def run(experiment: str, out: str):
        res = fjm("run", experiment, "--set", move, *sim, "--out", tmp_path / out, "--json")
        assert res.exit_code == 0, res.output
        return json.loads(res.stdout)["metrics"]

    m = run("paper/cnn", "r")
    assert m["status"] == "ok" and m["max_ss_error"] < 0.02
    assert 0.0 <= m["overshoot"] < 20.0 and 0.5 < m["rise_time"] < 2.0
    p = run("baselines/pd", "pd")
    # PD with the exact nominal feed-forward tracks the move itself: the reference's own
    # 10-90 % time T (x90 - x10), s(x10) = 0.1 and s(x90) = 0.9 (at 1 ms samples)
    from scipy.optimize import brentq

    def s(x: float) -> float:
        return float(np.polyval(tj.SMOOTHSTEP[::-1], x))

    x10, x90 = (brentq(lambda x, v=v: s(x) - v, 0.0, 1.0) for v in (0.1, 0.9))
    assert x90 == pytest.approx(1 - x10, abs=1e-12)  # s is symmetric about its middle
    assert p["rise_time"] == pytest.approx(2.0 * (x90 - x10), abs=2e-3)
    assert p["overshoot"] < 1e-6 and p["settling_time"] < 2.0


def test_the_step_meter_on_a_signal_with_known_steps():
    """An underdamped second-order step, y = 1 - e^(-z w t)(cos wd t + z/sqrt(1-z^2) sin wd t):
    overshoot exp(-pi z / sqrt(1 - z^2)), fed in uneven chunks."""
    z, w = 0.3, 4.0
    wd = w * np.sqrt(1 - z * z)
    t = np.arange(0.0, 8.0, 1e-4)
    y = 1 - np.exp(-z * w * t) * (np.cos(wd * t) + z / np.sqrt(1 - z * z) * np.sin(wd * t))
    meter = tj.StepMeter([(0.0, 8.0, 0.0, 1.0)])
    for a, b in [(0, 777), (777, 30_001), (30_001, t.size)]:
        meter.feed(t[a:b], y[a:b])
    m = meter.metrics()
    assert m["overshoot"] == pytest.approx(100 * np.exp(-np.pi * z / np.sqrt(1 - z * z)), rel=1e-4)
    inside = np.abs(y - 1) <= 0.02
    last_out = np.flatnonzero(~inside)[-1]
    assert m["settling_time"] == pytest.approx(t[last_out + 1], abs=1e-12)
    assert m["rise_time"] == pytest.approx(t[np.argmax(y >= 0.9)] - t[np.argmax(y >= 0.1)])


def test_the_error_bound_makes_a_spinning_link_diverged_with_its_reason(tmp_path):
    """The exact-model controller under the disturbance scenario spins the link (|e1| of
    1,449 rad by 30 s with no bound): now a diverged run, reason error bound, exit 1."""
    res = fjm(
        "run",
        "baselines/exact",
        "--overlay",
        "configs/scenarios/disturbance.yaml",
        "--out",
        tmp_path / "x",
        "--json",
    )
    assert res.exit_code == 1, res.output
    m = json.loads(res.stdout)["metrics"]
    assert m["status"] == "diverged" and m["reason"] == "error bound"
    assert 0 < m["diverged_at"] < 30.0 and m["itae"] is None
    saved = json.loads((tmp_path / "x" / "metrics.json").read_text())
    assert saved["reason"] == "error bound"
    free = fjm(
        "run",
        "baselines/exact",
        "--overlay",
        "configs/scenarios/disturbance.yaml",
        "--set",
        "simulation.error_bound=null",
        "--set",
        "simulation.duration=14.0",
        "--set",
        "simulation.steady_state_from=13.0",
        "--out",
        tmp_path / "y",
        "--json",
    )
    f = json.loads(free.stdout)["metrics"]
    assert free.exit_code == 0 and f["status"] == "ok" and f["max_abs_error"] > np.pi
    blow = fjm(
        "run",
        "paper/cnn",
        "--set",
        "simulation.error_bound=null",
        "--set",
        "plant.initial_state=[0.05, 0.0, 0.0, 0.0]",
        "--set",
        "simulation.duration=3.0",
        "--set",
        "simulation.steady_state_from=1.0",
        "--out",
        tmp_path / "z",
        "--json",
    )
    b = json.loads(blow.stdout)["metrics"]
    assert blow.exit_code == 1 and b["reason"] == "state bound"


def test_a_chain_tracks_moves_and_a_recorded_trajectory_of_one_column_per_joint(tmp_path):
    """The chain's PD with the rigid-model feed-forward is exact on the nominal chain: it tracks
    a move per joint to rounding, and the step metrics are the worst joint's (the longer move's
    10-90 % time). One trajectory mapping reads column 1 + i for joint i: the spline of sampled
    sines is the sines, and its run tracks as the sine run does."""
    moves = (
        "reference=[{kind: point-to-point, target: 0.5, move_time: 2.0, dwell: 2.0, repeat: 2},"
        " {kind: point-to-point, target: -0.3, move_time: 1.0, dwell: 3.0, repeat: 2}]"
    )
    sim = ["--set", "simulation.duration=8.0", "--set", "simulation.steady_state_from=4.0"]
    res = fjm("run", "chain/2link-pd", "--set", moves, *sim, "-o", tmp_path / "m", "--json")
    assert res.exit_code == 0, res.output
    m = json.loads(res.stdout)["metrics"]
    assert m["max_abs_error"] < 1e-10 and m["overshoot"] < 1e-6
    assert m["rise_time"] == pytest.approx(2.0 * 0.3985, abs=0.01)  # not the 1 s move's

    t = np.linspace(0.0, 9.0, 901)
    rows = "".join(f"{a!r},{0.2 * math.sin(a)!r},{0.2 * math.sin(1.5 * a)!r}\n" for a in t.tolist())
    (tmp_path / "q.csv").write_text("t,q0,q1\n" + rows)
    (tmp_path / "rec.yaml").write_text("reference: {kind: trajectory, file: q.csv}\n")
    rec = fjm("run", "chain/2link-pd", "--overlay", tmp_path / "rec.yaml", *sim,
              "-o", tmp_path / "r", "--json")  # fmt: skip
    sine = fjm("run", "chain/2link-pd", *sim, "-o", tmp_path / "s", "--json")
    assert rec.exit_code == 0 and sine.exit_code == 0, rec.output
    a, b = (json.loads(r.stdout)["metrics"]["per_joint"] for r in (sine, rec))
    assert b["itae"] == pytest.approx(a["itae"], rel=1e-3)

    (tmp_path / "one.csv").write_text("t,q0\n" + "".join(r.rsplit(",", 1)[0] + "\n"
                                                         for r in rows.splitlines()))  # fmt: skip
    (tmp_path / "one.yaml").write_text("reference: {kind: trajectory, file: one.csv}\n")
    bad = fjm("validate", "chain/2link-pd", "--overlay", tmp_path / "one.yaml", *sim)
    assert bad.exit_code == 2
    line = bad.output.strip().splitlines()[-1]
    assert "reference of joint 1 (column 2)" in line and "one.csv" in line
