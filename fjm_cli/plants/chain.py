"""Planar n-link flexible-joint chain in a vertical plane: Spong's reduced model.

    M(q) q'' + C(q, q') q' + g(q) + K (q - theta) = d_link
    J theta'' + K (theta - q)                     = tau + d_motor

q_1 is measured from the downward vertical, q_i (i > 1) relative to link i-1; the absolute
angle of link i is phi_i = q_1 + ... + q_i (phi = T q, T lower-triangular ones). With
a_ij = l_j (j < i), c_i (j = i), 0 (j > i), the centre of mass of link i is at
p_i = sum_j a_ij (sin phi_j, -cos phi_j). Lagrange in the absolute angles gives

    M^phi_jk = mu_jk cos(phi_j - phi_k) + delta_jk I_j,   mu_jk = sum_i m_i a_ij a_ik
    C^phi_jk = mu_jk sin(phi_j - phi_k) phi'_k            (Christoffel symbols)
    g^phi_j  = g beta_j sin phi_j,                        beta_j = sum_i m_i a_ij

and in the relative angles M = T' M^phi T, C = T' C^phi T, g = T' g^phi (T is constant).
Energy: E = 1/2 q'^T M q' + 1/2 theta'^T J theta' - g sum_j beta_j cos phi_j
+ 1/2 sum_i k_i (q_i - theta_i)^2.

State z[4i:4i+4] = [q_i, q_i', theta_i, theta_i'] per joint: joint i of the chain has the
layout of the single link (``fjm_cli.plants.single_link``), which is the chain with n = 1,
D = inertia + mass com_distance^2 and l = com_distance.

Nothing here allocates: the loop passes its scratch arrays in (``ChainWork``). The pieces of
the right-hand side are inlined into the loop (``jit_inline``): as calls they cost about a
third of a two-link run without a controller (measured). ``fjm_cli.loops.chain`` weighs this against
compile time: inlined everywhere, a kind took up to 214 s to compile (model-neural).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fjm_cli.core.jit import jit, jit_inline
from fjm_cli.core.trig import fsin_ir, fsincos_ir

# link parameters, in the row order of ChainParams.links
MASS, LENGTH, COM, INERTIA, STIFFNESS, MOTOR_INERTIA = range(6)
LINK_FIELDS = ("mass", "length", "com_distance", "inertia", "stiffness", "motor_inertia")


class ChainParams(NamedTuple):
    """links[p, i]: parameter p (MASS..MOTOR_INERTIA) of link i, SI units."""

    links: np.ndarray  # (6, n)
    gravity: float  # [m/s^2]


class ChainWork(NamedTuple):
    """Scratch of the chain's dynamics, for n links."""

    mu: np.ndarray  # (n, n) mu_jk [kg m^2]
    beta: np.ndarray  # (n,) beta_j [kg m]
    M: np.ndarray  # (n, n) M(q), then its L D L' factors
    b: np.ndarray  # (n,) right-hand side, then q''
    phi: np.ndarray  # (n,) absolute angles
    dphi: np.ndarray  # (n,) absolute rates
    links: np.ndarray  # (6, n) the parameters in effect (time-varying ones applied)


def chain_params(links: np.ndarray, gravity: float) -> ChainParams:
    return ChainParams(np.ascontiguousarray(links, dtype=np.float64), float(gravity))


def new_work(n: int) -> ChainWork:
    return ChainWork(
        np.zeros((n, n)), np.zeros(n), np.zeros((n, n)), np.zeros(n), np.zeros(n),
        np.zeros(n), np.zeros((6, n)),
    )  # fmt: skip


@jit
def coefficients(links: np.ndarray, mu: np.ndarray, beta: np.ndarray) -> None:
    """mu_jk and beta_j of the module docstring, from the link parameters."""
    n = links.shape[1]
    for j in range(n):
        for k in range(j, n):
            outer = 0.0  # mass of the links beyond k, each seen at l_j l_k
            for i in range(k + 1, n):
                outer += links[MASS, i]
            a_kj = links[COM, k] if j == k else links[LENGTH, j]
            v = links[MASS, k] * a_kj * links[COM, k] + links[LENGTH, j] * links[LENGTH, k] * outer
            mu[j, k] = v
            mu[k, j] = v
        outer = 0.0
        for i in range(j + 1, n):
            outer += links[MASS, i]
        beta[j] = links[MASS, j] * links[COM, j] + links[LENGTH, j] * outer


@jit_inline
def absolute(z: np.ndarray, phi: np.ndarray, dphi: np.ndarray) -> None:
    """phi = T q and phi' = T q' from the state z (q_i = z[4i], q_i' = z[4i + 1])."""
    a = 0.0
    da = 0.0
    for i in range(phi.shape[0]):
        a += z[4 * i]
        da += z[4 * i + 1]
        phi[i] = a
        dphi[i] = da


@jit_inline
def _suffix_sums(M: np.ndarray) -> None:
    """M_ab := sum_{j >= a} sum_{k >= b} M_jk, in place."""
    n = M.shape[0]
    for j in range(n - 2, -1, -1):
        for k in range(n):
            M[j, k] += M[j + 1, k]
    for j in range(n):
        for k in range(n - 2, -1, -1):
            M[j, k] += M[j, k + 1]


@jit_inline
def mass_and_bias(links, mu, beta, gravity: float, phi, dphi, M, h) -> None:
    """M = M(q) = T' M^phi T and h = C(q, q') q' + g(q) = T' (C^phi phi' + g^phi) in one
    pass: one sine and one cosine per pair of links (M^phi is symmetric in j, k and the sine
    of C^phi antisymmetric), one sine per link."""
    n = phi.shape[0]
    for j in range(n):
        M[j, j] = mu[j, j] + links[INERTIA, j]
        h[j] = gravity * beta[j] * fsin_ir(phi[j])
    for j in range(n):
        for k in range(j + 1, n):
            d = phi[j] - phi[k]
            s, c = fsincos_ir(d)
            M[j, k] = M[k, j] = mu[j, k] * c
            h[j] += mu[j, k] * s * dphi[k] * dphi[k]
            h[k] -= mu[j, k] * s * dphi[j] * dphi[j]
    _suffix_sums(M)
    for j in range(n - 2, -1, -1):
        h[j] += h[j + 1]


@jit_inline
def ldl_solve(M: np.ndarray, b: np.ndarray) -> None:
    """b := M^-1 b for symmetric positive definite M, factorised in place as L D L' (M := L
    below the diagonal, D on it): no square roots, so that n = 1 is the division b / M."""
    n = b.shape[0]
    for j in range(n):
        d = M[j, j]
        for k in range(j):
            d -= M[j, k] * M[j, k] * M[k, k]
        M[j, j] = d
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s -= M[i, k] * M[j, k] * M[k, k]
            M[i, j] = s / d
    for i in range(n):  # L y = b
        s = b[i]
        for k in range(i):
            s -= M[i, k] * b[k]
        b[i] = s
    for i in range(n - 1, -1, -1):  # D L' x = y
        s = b[i] / M[i, i]
        for k in range(i + 1, n):
            s -= M[k, i] * b[k]
        b[i] = s


@jit_inline
def chain_rhs(
    z: np.ndarray,
    tau: np.ndarray,
    d_link: np.ndarray,
    d_motor: np.ndarray,
    p: ChainParams,
    w: ChainWork,
    dz: np.ndarray,
    varying: bool = True,
) -> None:
    """dz[0:4n] of the module's equations with the parameters in w.links (time-varying ones
    applied by the caller) and the torques tau, d_link, d_motor [N m] per joint. Without
    ``varying``, w.mu and w.beta already hold the coefficients of w.links."""
    links = w.links
    n = links.shape[1]
    if varying:
        coefficients(links, w.mu, w.beta)
    absolute(z, w.phi, w.dphi)
    mass_and_bias(links, w.mu, w.beta, p.gravity, w.phi, w.dphi, w.M, w.b)
    for i in range(n):
        spring = links[STIFFNESS, i] * (z[4 * i] - z[4 * i + 2])  # joint torque [N m]
        w.b[i] = d_link[i] - w.b[i] - spring
        dz[4 * i] = z[4 * i + 1]
        dz[4 * i + 2] = z[4 * i + 3]
        dz[4 * i + 3] = (tau[i] + d_motor[i] + spring) / links[MOTOR_INERTIA, i]
    ldl_solve(w.M, w.b)
    for i in range(n):
        dz[4 * i + 1] = w.b[i]


# ------------------------------------------------------------------ for tests and docs/chain.md
def matrices(p: ChainParams, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, ...]:
    """(M(q), C(q, q'), g(q)) as new arrays, from the closed forms of the module docstring."""
    links = p.links
    n = links.shape[1]
    mu, beta = np.zeros((n, n)), np.zeros(n)
    coefficients(links, mu, beta)
    T = np.tril(np.ones((n, n)))
    phi, dphi = T @ q, T @ dq
    d = phi[:, None] - phi[None, :]
    Mphi = mu * np.cos(d) + np.diag(links[INERTIA])
    Cphi = mu * np.sin(d) * dphi[None, :]
    gphi = p.gravity * beta * np.sin(phi)
    return T.T @ Mphi @ T, T.T @ Cphi @ T, T.T @ gphi


def energy(p: ChainParams, z: np.ndarray) -> float:
    """Total energy of the module docstring [J], from the centre-of-mass kinematics."""
    links = p.links
    n = links.shape[1]
    q, dq, th, dth = z[0 : 4 * n : 4], z[1 : 4 * n : 4], z[2 : 4 * n : 4], z[3 : 4 * n : 4]
    phi, dphi = np.cumsum(q), np.cumsum(dq)
    E = 0.0
    x = y = vx = vy = 0.0  # the joint of link i and its velocity
    for i in range(n):
        c = links[COM, i]
        yc = y - c * np.cos(phi[i])  # height of the centre of mass
        vxc, vyc = vx + c * np.cos(phi[i]) * dphi[i], vy + c * np.sin(phi[i]) * dphi[i]
        E += 0.5 * links[MASS, i] * (vxc**2 + vyc**2) + 0.5 * links[INERTIA, i] * dphi[i] ** 2
        E += links[MASS, i] * p.gravity * yc
        E += 0.5 * links[MOTOR_INERTIA, i] * dth[i] ** 2
        E += 0.5 * links[STIFFNESS, i] * (q[i] - th[i]) ** 2
        L = links[LENGTH, i]
        x, y = x + L * np.sin(phi[i]), y - L * np.cos(phi[i])
        vx, vy = vx + L * np.cos(phi[i]) * dphi[i], vy + L * np.sin(phi[i]) * dphi[i]
    return float(E)
