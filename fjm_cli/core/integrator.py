"""Classical fixed-step Runge-Kutta 4. Knows no physics.

The tableau is held as named constants and checked on import. ``rk4_step`` is the pure generic
step for any ``f(t, y)``, built from ``stage_state`` and ``combine``. The compiled closed loop
(``loops.rk4._run_steps``) applies the same tableau written inline, using that A is
subdiagonal (checked here) to accumulate the stages as they come: numba cannot cache a compiled
function that takes another compiled function as an argument.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from fjm_cli.core.jit import jit, jit_inline

RK4_C = np.array([0.0, 0.5, 0.5, 1.0])
RK4_A = np.array(
    [
        [0.0, 0.0, 0.0, 0.0],
        [0.5, 0.0, 0.0, 0.0],
        [0.0, 0.5, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ]
)
RK4_B = np.array([1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0])
N_STAGES = 4


def order_conditions(A: np.ndarray, b: np.ndarray, c: np.ndarray) -> dict[str, float]:
    """Residuals of the eight order conditions up to order 4 (Butcher), plus row sums."""
    return {
        "row_sum": float(np.max(np.abs(A.sum(axis=1) - c))),
        "b.1 = 1": float(b.sum() - 1.0),
        "b.c = 1/2": float(b @ c - 1 / 2),
        "b.c^2 = 1/3": float(b @ c**2 - 1 / 3),
        "b.Ac = 1/6": float(b @ A @ c - 1 / 6),
        "b.c^3 = 1/4": float(b @ c**3 - 1 / 4),
        "b.(c*Ac) = 1/8": float(b @ (c * (A @ c)) - 1 / 8),
        "b.Ac^2 = 1/12": float(b @ A @ c**2 - 1 / 12),
        "b.AAc = 1/24": float(b @ A @ A @ c - 1 / 24),
    }


def _check_tableau() -> None:
    res = order_conditions(RK4_A, RK4_B, RK4_C)
    bad = {k: v for k, v in res.items() if abs(v) > 1e-14}
    if bad or np.any(np.triu(RK4_A) != 0.0):
        raise AssertionError(f"RK4 tableau is inconsistent: {bad}")
    if np.any(np.tril(RK4_A, -2) != 0.0):  # loops.rk4._run_steps uses A[s, s-1] alone
        raise AssertionError("RK4 tableau: A must be non-zero on its subdiagonal only")


_check_tableau()


@jit
def stage_state(y: np.ndarray, h: float, K: np.ndarray, s: int, out: np.ndarray) -> None:
    """out = y + h sum_{j<s} A[s, j] K[j]: the argument of stage s."""
    for i in range(y.shape[0]):
        acc = 0.0
        for j in range(s):
            acc += RK4_A[s, j] * K[j, i]
        out[i] = y[i] + h * acc


@jit
def combine(y: np.ndarray, h: float, K: np.ndarray, out: np.ndarray) -> None:
    """out = y + h sum_s b[s] K[s]: the new state (``out`` may alias ``y``)."""
    for i in range(y.shape[0]):
        acc = 0.0
        for s in range(N_STAGES):
            acc += RK4_B[s] * K[s, i]
        out[i] = y[i] + h * acc


@jit_inline
def stage_argument(s: int, dt: float, z, prev, zn, zs) -> None:
    """For the compiled loops, stage s >= 1 with A subdiagonal (checked above): add the
    previous stage's rate ``prev`` with its weight b[s-1] to the running sum ``zn`` (which
    starts as z) and form the argument of stage s, zs = z + dt A[s, s-1] prev."""
    h_a, h_b = RK4_A[s, s - 1] * dt, RK4_B[s - 1] * dt
    for i in range(z.shape[0]):
        zn[i] += h_b * prev[i]
        zs[i] = z[i] + h_a * prev[i]


@jit_inline
def finish_step(dt: float, z, zn, K, bound: float) -> bool:
    """z = zn + dt b[3] K (K: the last stage's rate); whether a component of the new z is
    non-finite or beyond ``bound`` (divergence)."""
    h_b = RK4_B[N_STAGES - 1] * dt
    diverged = False
    for i in range(z.shape[0]):
        z[i] = zn[i] + h_b * K[i]
        diverged |= not (abs(z[i]) <= bound)  # also catches NaN
    return diverged


def rk4_step(f: Callable[[float, np.ndarray], np.ndarray], t: float, y: np.ndarray, h: float):
    """One classical RK4 step of dy/dt = f(t, y); pure, returns the new state."""
    y = np.asarray(y, dtype=np.float64)
    K = np.empty((N_STAGES, y.shape[0]))
    ys = np.empty_like(y)
    for s in range(N_STAGES):
        stage_state(y, h, K, s, ys)
        K[s] = f(t + RK4_C[s] * h, ys)
    out = np.empty_like(y)
    combine(y, h, K, out)
    return out


def rk4_solve(f, t_span: tuple[float, float], y0: np.ndarray, n_steps: int) -> np.ndarray:
    """Integrate with n_steps equal RK4 steps; returns the state at t_span[1]."""
    t0, t1 = t_span
    h = (t1 - t0) / n_steps
    y = np.asarray(y0, dtype=np.float64)
    for k in range(n_steps):
        y = rk4_step(f, t0 + k * h, y, h)
    return y
