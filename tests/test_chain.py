"""The n-link chain (plants.chain, loops.chain, controllers.chain) against mathematics anyone
can check: Lagrange's equations, energy, the skew identity, solve_ivp, and the single link."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fjm_cli.plants import chain as ch
from fjm_cli.sim.simulation import build, simulate

RNG = np.random.default_rng(7)


def random_chain(n: int, rng=RNG) -> ch.ChainParams:
    links = rng.uniform(0.5, 1.5, (6, n))
    links[ch.COM] = links[ch.LENGTH] * rng.uniform(0.2, 1.0, n)
    links[ch.INERTIA] *= 0.1
    links[ch.STIFFNESS] *= 100.0
    return ch.chain_params(links, 9.81)


def link_dicts(p: ch.ChainParams, state: np.ndarray | None = None) -> list[dict]:
    n = p.links.shape[1]
    out = []
    for i in range(n):
        d = {f: float(p.links[j, i]) for j, f in enumerate(ch.LINK_FIELDS)}
        if state is not None:
            d["initial_state"] = [float(v) for v in state[4 * i : 4 * i + 4]]
        out.append(d)
    return out


def kinetic_potential(p: ch.ChainParams, q, dq) -> tuple[float, float]:
    """Rigid-body T and V of the links alone (no motors, no springs), from energy()."""
    n = p.links.shape[1]
    z = np.zeros(4 * n)
    z[0::4], z[1::4], z[2::4] = q, dq, q  # theta = q: no spring energy; theta' = 0
    zv = z.copy()
    zv[1::4] = 0.0
    V = ch.energy(p, zv)
    return ch.energy(p, z) - V, V


@pytest.mark.parametrize("n", [1, 2, 3])
def test_mass_matrix_is_the_kinetic_energy_and_spd(n):
    """1/2 q'^T M q' equals the kinetic energy of the centre-of-mass kinematics, and M is
    symmetric positive definite, at random states."""
    for _ in range(5):
        p = random_chain(n)
        q, dq = RNG.normal(size=n), RNG.normal(size=n)
        M, _, _ = ch.matrices(p, q, dq)
        T, _ = kinetic_potential(p, q, dq)
        assert np.allclose(M, M.T, rtol=0, atol=1e-14)
        assert np.linalg.eigvalsh(M).min() > 0
        assert 0.5 * dq @ M @ dq == pytest.approx(T, rel=1e-12)


@pytest.mark.parametrize("n", [2, 3])
def test_christoffel_gravity_and_skew_symmetry(n):
    """C from the Christoffel symbols of M (finite differences), g = dV/dq, and M' - 2C
    skew-symmetric, at random states."""
    h = 1e-6
    for _ in range(5):
        p = random_chain(n)
        q, dq = RNG.normal(size=n), RNG.normal(size=n)
        _, C, g = ch.matrices(p, q, dq)
        dM = np.zeros((n, n, n))  # dM[i] = dM/dq_i
        dV = np.zeros(n)
        for i in range(n):
            e = np.zeros(n)
            e[i] = h
            dM[i] = (ch.matrices(p, q + e, dq)[0] - ch.matrices(p, q - e, dq)[0]) / (2 * h)
            dV[i] = (kinetic_potential(p, q + e, dq)[1] - kinetic_potential(p, q - e, dq)[1]) / (
                2 * h
            )
        # C_kj = sum_i Gamma_ijk dq_i, Gamma = 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k)
        C_fd = np.zeros((n, n))
        for k in range(n):
            for j in range(n):
                C_fd[k, j] = sum(
                    0.5 * (dM[i][k, j] + dM[j][k, i] - dM[k][i, j]) * dq[i] for i in range(n)
                )
        assert np.abs(C - C_fd).max() < 1e-7 * max(1.0, np.abs(C).max())
        assert np.abs(g - dV).max() < 1e-6 * max(1.0, np.abs(g).max())
        Mdot = np.einsum("ijk,i->jk", dM, dq)
        N = Mdot - 2 * C
        assert np.abs(N + N.T).max() < 1e-7 * max(1.0, np.abs(N).max())


@pytest.mark.parametrize("n", [1, 2, 3])
def test_compiled_rhs_solves_the_lagrange_equations(n):
    """The loop's M q'' = K (theta - q) - C q' - g (Cholesky, in place) against numpy."""
    p = random_chain(n)
    w = ch.new_work(n)
    w.links[:] = p.links
    for _ in range(5):
        z = RNG.normal(size=4 * n)
        tau, dl, dm = RNG.normal(size=n), RNG.normal(size=n), RNG.normal(size=n)
        dz = np.zeros(4 * n)
        ch.chain_rhs(z, tau, dl, dm, p, w, dz)
        q, dq, th, dth = z[0::4], z[1::4], z[2::4], z[3::4]
        M, C, g = ch.matrices(p, q, dq)
        K = p.links[ch.STIFFNESS]
        ddq = np.linalg.solve(M, K * (th - q) - C @ dq - g + dl)
        ddth = (tau + dm - K * (th - q)) / p.links[ch.MOTOR_INERTIA]
        np.testing.assert_allclose(dz[1::4], ddq, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(dz[3::4], ddth, rtol=1e-13, atol=1e-13)
        np.testing.assert_array_equal(dz[0::4], dq)
        np.testing.assert_array_equal(dz[2::4], dth)


def free_chain(n: int, dt: float, duration: float, state) -> dict:
    p = random_chain(n, np.random.default_rng(3))
    return {
        "plant": {"kind": "chain", "gravity": 9.81, "links": link_dicts(p, state)},
        "controller": {"kind": "none"},
        "simulation": {
            "dt": dt,
            "duration": duration,
            "steady_state_from": 0.0,
            "record_every": round(0.01 / dt),
        },
    }


def energy_drift(exp: dict) -> float:
    r = simulate(exp)
    links = np.array([[lk[f] for lk in exp["plant"]["links"]] for f in ch.LINK_FIELDS])
    p = ch.chain_params(links, 9.81)
    n = links.shape[1]
    E = []
    for k in range(len(r.time)):
        z = np.zeros(4 * n)
        for j, name in enumerate(("q_l", "dq_l", "q_r", "dq_r")):
            z[j::4] = r[name][k]
        E.append(ch.energy(p, z))
    E = np.array(E)
    return float(np.abs(E - E[0]).max() / np.abs(E).max())


def test_energy_is_conserved_to_the_rk4_error():
    """tau = 0, no damping: the total energy drifts by at most 1e-10 relative over 10 s at
    dt = 1e-4 (2 links released far from rest; measured 3.9e-12), and the drift falls with
    the step like RK4's global error, dt^4 (measured order 4.4 between 2e-4 and 1e-4)."""
    state = np.array([0.8, 0.0, 0.5, 0.0, -0.6, 1.0, -0.2, 0.0])
    fine = energy_drift(free_chain(2, 1e-4, 10.0, state))
    assert fine < 1e-10
    coarse = energy_drift(free_chain(2, 2e-4, 10.0, state))
    order = np.log(coarse / fine) / np.log(2.0)
    assert 3.5 < order < 5.0, (fine, coarse, order)


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("kind", ["none", "pd", "neural", "model-neural"])
def test_chain_agrees_with_dop853(n, kind):
    """The compiled RK4 loop against solve_ivp DOP853 at rtol = atol = 1e-12 on the same
    closed-loop right-hand side, over 2 s: every state to 1e-6."""
    # light links (the paper's link, each), where the paper's neural controller stays bounded
    p = random_chain(n, np.random.default_rng(11))
    p.links[:] = np.array([[0.2, 0.05, 0.02, 1.27e-3, 7.47, 0.216]]).T * np.linspace(1, 0.7, n)
    state = np.zeros(4 * n)
    if kind in ("none", "pd"):  # released away from rest (the paper's CNN diverges from it)
        state[0::4], state[2::4] = 0.3, -0.2
    ctrl = {"kind": kind}
    if kind == "pd":
        ctrl.update(kp=50.0, kd=5.0)
    exp = {
        "plant": {"kind": "chain", "links": link_dicts(p, state)},
        "controller": ctrl,
        "reference": {"amplitude": 0.2, "frequency": 1.0},
        "simulation": {
            "dt": 1e-4,
            "duration": 2.0,
            "steady_state_from": 1.0,
            "record_every": 20000,
        },
    }
    from fjm_cli.io.config import validate

    e = validate(exp)
    loop = build(e)
    ref = solve_ivp(loop.rhs, (0.0, 2.0), loop.z0, method="DOP853", rtol=1e-12, atol=1e-12)
    assert ref.success
    z = loop.z0.copy()
    rec = np.zeros((3, 1 + (len(loop.signals)) * n))
    acc = loop.new_accumulator()
    status, k = loop.run(z, 0, 20000, 1e-4, 20000, 1.0, 1e6, rec, acc)
    assert status == 0 and k == 20000
    err = np.abs(z - ref.y[:, -1]).max() / max(1.0, np.abs(ref.y[:, -1]).max())
    print(f"{kind} n={n}: max error against DOP853 {err:.1e}")
    assert err < 1e-6, err


# Dyadic values, so that both parametrisations (D, m, l) and (m, c, I = D - m c^2) hold the
# same floating-point numbers (D = I + m c^2 and m g l = g (m c) exactly): what remains to
# compare is the two implementations, not the rounding of a change of parameters.
SINGLE = {"link_inertia": 2.0**-10, "motor_inertia": 0.25, "mass": 0.25, "com_distance": 2.0**-6}


def one_link_pair(
    controller: dict, uncertainty: dict | None = None, x0: list[float] | None = None
) -> tuple[dict, dict]:
    """The same experiment as a single link and as a chain of one link:
    D = inertia + mass com_distance^2, l = com_distance."""
    x0 = x0 or [0.0, 0.0, 0.0, 0.0]
    m, c = SINGLE["mass"], SINGLE["com_distance"]
    single = {
        "plant": {**SINGLE, "gravity": 9.75, "stiffness": 7.5, "initial_state": x0},
        "controller": controller,
        "simulation": {"duration": 5.0, "steady_state_from": 2.0, "record_every": 50},
        "uncertainty": uncertainty or {},
    }
    link = {
        "mass": m,
        "length": 0.03125,
        "com_distance": c,
        "inertia": SINGLE["link_inertia"] - m * c * c,
        "stiffness": 7.5,
        "motor_inertia": SINGLE["motor_inertia"],
        "initial_state": x0,
    }
    chain = copy.deepcopy(single)
    chain["plant"] = {"kind": "chain", "gravity": 9.75, "links": [link]}
    return single, chain


KINDS = {
    "none": {"kind": "none"},
    "neural": {"kind": "neural"},
    "rbf": {"kind": "neural", "approximator": {"kind": "rbf", "nodes": 5}},
    "model-neural": {"kind": "model-neural"},
    "model-neural-J": {"kind": "model-neural", "adaptive_inertia": {"gain": 0.01}},
    "pd": {"kind": "pd", "kp": 5.0, "kd": 0.5},
}


# what the chain's controllers record as "true" includes the disturbances (the single link's
# does not), so these agree only without them
TRUE_VALUES = {"E1_true", "Delta2_true", "E2bar_true", "eps2_true", "f1_true", "f2_true"}


def assert_same_run(a, b, disturbed: bool = False) -> None:
    assert a.status == b.status and a.t_end == b.t_end
    assert a.status == "ok"  # a comparison of two diverged runs would be a weak one
    for key in ("itae", "iae", "ise", "max_abs_error", "max_ss_error", "control_energy",
                "max_abs_tau", "tau_variation"):  # fmt: skip
        assert b.metrics[key] == pytest.approx(a.metrics[key], rel=1e-12, abs=1e-15), key
        assert b.metrics["per_joint"][key] == [b.metrics[key]]
    for name in ("q_l", "dq_l", "q_r", "dq_r", "e1", "tau", "tau_cmd"):
        scale = max(1.0, np.abs(a[name]).max())
        assert np.abs(b[name][:, 0] - a[name]).max() <= 1e-12 * scale, name
    shared = set(a.signals) & set(b.signals) - {"time"} - (TRUE_VALUES if disturbed else set())
    for name in shared:
        scale = max(1.0, np.abs(a[name]).max())
        assert np.abs(b[name][:, 0] - a[name]).max() <= 1e-10 * scale, name


@pytest.mark.parametrize("kind", list(KINDS))
def test_one_link_chain_is_the_single_link(kind):
    """A chain of one link gives the single-link result to 1e-12, for every controller kind."""
    # away from rest where the controller allows it (the paper's CNN diverges from an offset)
    x0 = None if KINDS[kind]["kind"] == "neural" else [0.05, 0.0, -0.02, 0.0]
    single, chain = one_link_pair(KINDS[kind], x0=x0)
    assert_same_run(simulate(single), simulate(chain))


def test_one_link_chain_under_uncertainty_is_the_single_link():
    """The same with drift, a step, a disturbance sine, random torques, noise and actuator
    limits: the chain's per-link encodings of them reduce to the single link's."""
    unc = {
        "parameters": {
            "stiffness": {"drift": {"amplitude": 0.2}, "steps": [{"time": 1.0, "change": 0.1}]}
        },
        "disturbances": {
            "link": {"sines": [{"amplitude": 0.01, "frequency": 3.0}]},
            "motor": {"random": {"std": 0.01, "seed": 4}},
        },
        "noise": {"std": [1e-4, 1e-3, 1e-4, 1e-3], "seed": 2},
        "actuator": {"max_torque": 2.0, "max_rate": 50.0},
    }  # fmt: skip
    single, chain = one_link_pair(KINDS["neural"], unc)
    assert_same_run(simulate(single), simulate(chain), disturbed=True)
