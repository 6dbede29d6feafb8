"""Function approximators: the Chebyshev network of eq. (3)-(5) and the Gaussian RBF network.

Both are linear in their weights, F_hat(x) = W^T phi(x), so a network is fully described by its
basis phi. Each basis comes with its Jacobian d phi / d x, used to differentiate the network
outputs along a trajectory (the lumped unknown parts Delta2 and eps2 of eq. (18) and (24)).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fjm_cli.core.jit import jit

CHEBYSHEV = 0
RBF = 1
N_INPUTS = 4  # the networks take the plant state x as input (docs/paper.md)


class Network(NamedTuple):
    kind: int  # CHEBYSHEV or RBF
    order: int  # Chebyshev order n (ignored for RBF)
    centers: np.ndarray  # RBF centres c_j, shape (nodes, 4); shape (0, 4) for Chebyshev
    width: float  # RBF width b (ignored for Chebyshev)


def chebyshev(order: int) -> Network:
    if order < 1:
        raise ValueError("Chebyshev order must be >= 1")
    return Network(CHEBYSHEV, int(order), np.zeros((0, N_INPUTS)), 0.0)


def rbf(centers: np.ndarray, width: float) -> Network:
    c = np.ascontiguousarray(centers, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != N_INPUTS or c.shape[0] < 1:
        raise ValueError("RBF centres must have shape (nodes, 4)")
    if not width > 0:
        raise ValueError("RBF width must be positive")
    return Network(RBF, 0, c, float(width))


def n_basis(net: Network) -> int:
    """Length of phi: 1 + m n for Chebyshev (eq. 4), the node count for RBF."""
    if net.kind == CHEBYSHEV:
        return 1 + N_INPUTS * net.order
    return net.centers.shape[0]


@jit
def chebyshev_basis(x: np.ndarray, order: int, out: np.ndarray) -> None:
    """phi(x) = (1, T1(x1)..Tn(x1), ..., T1(xm)..Tn(xm)), eq. (4); T1(x) = x, recursion (3)."""
    out[0] = 1.0
    for j in range(N_INPUTS):
        t_prev, t_cur = 1.0, x[j]
        base = 1 + j * order
        out[base] = t_cur
        for i in range(1, order):
            t_prev, t_cur = t_cur, 2.0 * x[j] * t_cur - t_prev
            out[base + i] = t_cur


@jit
def chebyshev_jacobian(x: np.ndarray, order: int, out: np.ndarray) -> None:
    """d phi_i / d x_j; T'_{i+1} = 2 T_i + 2 x T'_i - T'_{i-1}, from eq. (3)."""
    out[:, :] = 0.0
    for j in range(N_INPUTS):
        t_prev, t_cur = 1.0, x[j]
        d_prev, d_cur = 0.0, 1.0
        base = 1 + j * order
        out[base, j] = d_cur
        for i in range(1, order):
            t_next = 2.0 * x[j] * t_cur - t_prev
            d_next = 2.0 * t_cur + 2.0 * x[j] * d_cur - d_prev
            t_prev, t_cur = t_cur, t_next
            d_prev, d_cur = d_cur, d_next
            out[base + i, j] = d_cur


@jit
def rbf_basis(x: np.ndarray, centers: np.ndarray, width: float, out: np.ndarray) -> None:
    """h_j = exp(-||x - c_j||^2 / (2 b^2))."""
    for n in range(centers.shape[0]):
        r2 = 0.0
        for j in range(N_INPUTS):
            d = x[j] - centers[n, j]
            r2 += d * d
        out[n] = np.exp(-r2 / (2.0 * width * width))


@jit
def rbf_jacobian(x: np.ndarray, centers: np.ndarray, width: float, out: np.ndarray) -> None:
    """d h_n / d x_j = -h_n (x_j - c_nj) / b^2."""
    for n in range(centers.shape[0]):
        r2 = 0.0
        for j in range(N_INPUTS):
            d = x[j] - centers[n, j]
            r2 += d * d
        h = np.exp(-r2 / (2.0 * width * width))
        for j in range(N_INPUTS):
            out[n, j] = -h * (x[j] - centers[n, j]) / (width * width)


@jit
def basis(
    x: np.ndarray, kind: int, order: int, centers: np.ndarray, width: float, out: np.ndarray
) -> None:
    """phi(x) into ``out``; only x[0:4] is read, so x may be the whole closed-loop state."""
    if kind == CHEBYSHEV:
        chebyshev_basis(x, order, out)
    else:
        rbf_basis(x, centers, width, out)


@jit
def basis_jacobian(
    x: np.ndarray, kind: int, order: int, centers: np.ndarray, width: float, out: np.ndarray
) -> None:
    """d phi / d x, shape (nb, 4), into ``out``."""
    if kind == CHEBYSHEV:
        chebyshev_jacobian(x, order, out)
    else:
        rbf_jacobian(x, centers, width, out)


def phi(net: Network, x: np.ndarray) -> np.ndarray:
    """phi(x) as a new array (for tests and post-processing)."""
    out = np.empty(n_basis(net))
    basis(np.asarray(x, dtype=np.float64), net.kind, net.order, net.centers, net.width, out)
    return out


def phi_jacobian(net: Network, x: np.ndarray) -> np.ndarray:
    out = np.empty((n_basis(net), N_INPUTS))
    basis_jacobian(
        np.asarray(x, dtype=np.float64), net.kind, net.order, net.centers, net.width, out
    )
    return out


@jit
def reference_basis(
    r: tuple,
    kind: int,
    order: int,
    centers: np.ndarray,
    width: float,
    scales: np.ndarray,
    n_coulomb: int,
    v0: float,
    ratio: float,
    out: np.ndarray,
) -> None:
    """phi of the reference (docs/controllers.md, "Networks that learn"): of u = (tanh(q_ld / s_0),
    tanh(q_ld' / s_1)), either (1, T1..Tn(u_0), T1..Tn(u_1)) (Chebyshev, eq. 3-4) or the
    Gaussians of the RBF centres' first two coordinates; then ``n_coulomb`` smooth Coulomb-like
    terms tanh(q_ld' / (v0 ratio^j)), j = 0..n_coulomb - 1. The state never enters, so the
    network closes no loop through the link's lightly damped mode."""
    u0 = np.tanh(r[0] / scales[0])
    u1 = np.tanh(r[1] / scales[1])
    if kind == CHEBYSHEV:
        out[0] = 1.0
        for j in range(2):
            x = u0 if j == 0 else u1
            t_prev, t_cur = 1.0, x
            base = 1 + j * order
            out[base] = t_cur
            for i in range(1, order):
                t_prev, t_cur = t_cur, 2.0 * x * t_cur - t_prev
                out[base + i] = t_cur
        o = 1 + 2 * order
    else:
        for n in range(centers.shape[0]):
            d0, d1 = u0 - centers[n, 0], u1 - centers[n, 1]
            out[n] = np.exp(-(d0 * d0 + d1 * d1) / (2.0 * width * width))
        o = centers.shape[0]
    v = v0
    for j in range(n_coulomb):
        out[o + j] = np.tanh(r[1] / v)
        v *= ratio


def n_reference_basis(net: Network, n_coulomb: int) -> int:
    """Length of ``reference_basis``: 1 + 2n (Chebyshev) or the node count, plus n_coulomb."""
    base = 1 + 2 * net.order if net.kind == CHEBYSHEV else net.centers.shape[0]
    return base + n_coulomb
