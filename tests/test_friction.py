"""Friction (``uncertainty.friction``): with tau = 0 the total energy falls, and its rate is the
friction power, on the single link and per joint on the chain."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from fjm_cli.cli.main import app
from fjm_cli.io.trace import read_trace
from fjm_cli.plants import chain as ch

FRICTION = {
    "link": {"viscous": 0.002, "coulomb": 0.002, "velocity": 2.0},
    "motor": {"viscous": 0.02, "coulomb": 0.01, "velocity": 2.0},
}
DT = 1e-4  # v_s = 2 rad/s: the link swings at up to 30 rad/s, and the tanh's knee must be
# resolved by the step for the difference below to be accurate (a sharper knee is physics, but
# a rougher signal)


def run(tmp_path, exp: dict):
    f = tmp_path / "e.yaml"
    f.write_text(yaml.safe_dump(exp))
    res = CliRunner().invoke(app, ["run", str(f), "--out", str(tmp_path / "r")])
    assert res.exit_code == 0, res.output
    return read_trace(tmp_path / "r" / "trace.h5")


def sim(duration: float) -> dict:
    return {"dt": DT, "duration": duration, "steady_state_from": 0.0, "record_every": 1}


def single_link_energy(t, p) -> np.ndarray:
    q, dq, th, dth = (t[s] for s in ("q_l", "dq_l", "q_r", "dq_r"))
    mgl = p["mass"] * p["gravity"] * p["com_distance"]
    return (
        0.5 * p["link_inertia"] * dq**2 + 0.5 * p["motor_inertia"] * dth**2
        + mgl * (1 - np.cos(q)) + 0.5 * p["stiffness"] * (q - th) ** 2
    )  # fmt: skip


def check_rate(E: np.ndarray, power: np.ndarray) -> None:
    """E falls monotonically, and its fourth-order central difference is the friction power
    (to 1e-6 of the power's scale: the difference's O(dt^4) and RK4's error)."""
    assert np.all(np.diff(E) <= 1e-15 * E[0]), "the energy rose"
    assert E[-1] < 0.9 * E[0]  # the friction did something
    dE = (-E[4:] + 8 * E[3:-1] - 8 * E[1:-3] + E[:-4]) / (12 * DT)
    P = power[2:-2]
    assert np.abs(dE - P).max() < 1e-6 * np.abs(P).max(), np.abs(dE - P).max()


def test_single_link_energy_falls_at_the_friction_power(tmp_path):
    plant = {"kind": "single-link", "initial_state": [0.3, 0.0, -0.1, 0.5]}
    t = run(tmp_path, {
        "name": "friction", "plant": plant, "controller": {"kind": "none"},
        "simulation": sim(2.0), "uncertainty": {"friction": FRICTION},
    })  # fmt: skip
    p = t.experiment["plant"]
    E = single_link_energy(t, p)
    # the recorded torques are the friction's (nothing else acts): check them against the law
    fl, fm = FRICTION["link"], FRICTION["motor"]
    expect_link = -(fl["viscous"] * t["dq_l"] + fl["coulomb"] * np.tanh(t["dq_l"] / 2.0))
    expect_motor = -(fm["viscous"] * t["dq_r"] + fm["coulomb"] * np.tanh(t["dq_r"] / 2.0))
    np.testing.assert_allclose(t["d_link"], expect_link, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(t["d_motor"], expect_motor, rtol=1e-12, atol=1e-15)
    check_rate(E, t["dq_l"] * t["d_link"] + t["dq_r"] * t["d_motor"])


def test_chain_friction_per_joint(tmp_path):
    """Shared friction on every joint plus a joint's own (``uncertainty.links``)."""
    link = {"mass": 0.2, "length": 0.05, "com_distance": 0.02, "inertia": 1.27e-3,
            "stiffness": 7.47, "motor_inertia": 0.216}  # fmt: skip
    links = [
        {**link, "initial_state": [0.8, 0.0, 0.5, 0.0]},
        {**link, "initial_state": [-0.6, 1.0, -0.2, 0.0]},
    ]
    own = {"motor": {"viscous": 0.05, "coulomb": 0.0}}
    t = run(tmp_path, {
        "name": "friction-chain", "plant": {"kind": "chain", "links": links},
        "controller": {"kind": "none"}, "simulation": sim(1.0),
        "uncertainty": {"friction": FRICTION, "links": [{}, {"friction": own}]},
    })  # fmt: skip
    L = np.array([[lk[f] for lk in t.experiment["plant"]["links"]] for f in ch.LINK_FIELDS])
    p = ch.chain_params(L, 9.81)
    n = 2
    E = []
    for k in range(len(t["time"])):
        z = np.zeros(4 * n)
        for j, name in enumerate(("q_l", "dq_l", "q_r", "dq_r")):
            z[j::4] = t[name][k]
        E.append(ch.energy(p, z))
    dq, dth = np.atleast_2d(t["dq_l"]), np.atleast_2d(t["dq_r"])
    dl, dm = np.atleast_2d(t["d_link"]), np.atleast_2d(t["d_motor"])
    fm = FRICTION["motor"]
    expect = -(fm["viscous"] + 0.05) * dth[:, 1] - fm["coulomb"] * np.tanh(dth[:, 1] / 2.0)
    np.testing.assert_allclose(dm[:, 1], expect, rtol=1e-12, atol=1e-15)
    check_rate(np.array(E), (dq * dl + dth * dm).sum(axis=1))


@pytest.mark.parametrize("bad", ["viscous=-1", "velocity=0", "coulomb=x"])
def test_bad_friction_is_one_line(tmp_path, bad):
    res = CliRunner().invoke(
        app, ["validate", "paper/cnn", "--set", f"uncertainty.friction.link.{bad}"]
    )
    assert res.exit_code == 2
    assert "uncertainty.friction.link" in res.output and "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1, res.output
