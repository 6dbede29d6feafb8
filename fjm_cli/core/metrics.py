"""Tracking metrics (docs/files.md), accumulated step by step over every integration step.

Integrals use the trapezoidal rule on the step grid (second order in dt); e = e1 = q_l - q_ld.
``tau_variation`` is the total variation of the applied torque per second: the sum over every
step of |tau(k+1) - tau(k)|, divided by the duration [N m/s].
"""

from __future__ import annotations

import math

import numpy as np

from fjm_cli.core.jit import jit
from fjm_cli.core.metric_names import METRIC_KEYS, METRIC_UNITS

__all__ = ["METRIC_KEYS", "METRIC_UNITS", "accumulate", "finalize", "metrics_of_samples"]

# accumulator layout
ITAE, IAE, ISE, ENERGY, MAX_E, MAX_SS, MAX_TAU, T_PREV, E_PREV, TAU_PREV, COUNT, TV = range(12)
N_ACC = 12


def new_accumulator() -> np.ndarray:
    acc = np.zeros(N_ACC)
    acc[MAX_SS] = -1.0  # no steady-state sample yet
    return acc


@jit
def accumulate(acc: np.ndarray, t: float, e: float, tau: float, ss_from: float) -> None:
    """Add the sample (t, e, tau); integrals get the trapezoid from the previous sample."""
    ae = abs(e)
    if acc[COUNT] > 0:
        h = t - acc[T_PREV]
        ae0 = abs(acc[E_PREV])
        acc[ITAE] += 0.5 * h * (acc[T_PREV] * ae0 + t * ae)
        acc[IAE] += 0.5 * h * (ae0 + ae)
        acc[ISE] += 0.5 * h * (acc[E_PREV] ** 2 + e * e)
        acc[ENERGY] += 0.5 * h * (acc[TAU_PREV] ** 2 + tau * tau)
        acc[TV] += abs(tau - acc[TAU_PREV])  # total variation: chattering
    acc[MAX_E] = max(acc[MAX_E], ae)
    if t >= ss_from:
        acc[MAX_SS] = max(acc[MAX_SS], ae)
    acc[MAX_TAU] = max(acc[MAX_TAU], abs(tau))
    acc[T_PREV], acc[E_PREV], acc[TAU_PREV] = t, e, tau
    acc[COUNT] += 1


@jit
def error_beyond(acc: np.ndarray, bound: float) -> bool:
    """Whether the largest |e1| so far is beyond ``bound`` (or not finite), for any joint:
    ``acc`` is one accumulator, or one per joint (C-ordered: ``flat`` indexes it in place;
    a ``reshape`` was a helper call at every step)."""
    flat = acc.flat
    for j in range(acc.size // N_ACC):  # noqa: SIM110 (numba: no generator here)
        if not flat[j * N_ACC + MAX_E] <= bound:
            return True
    return False


def finalize(acc: np.ndarray, t0: float = 0.0) -> dict[str, float | None]:
    """The metric values of an accumulator; rmse = sqrt(ISE / duration)."""
    duration = acc[T_PREV] - t0
    return {
        "itae": float(acc[ITAE]),
        "iae": float(acc[IAE]),
        "ise": float(acc[ISE]),
        "rmse": math.sqrt(acc[ISE] / duration) if duration > 0 else None,
        "max_abs_error": float(acc[MAX_E]),
        "max_ss_error": float(acc[MAX_SS]) if acc[MAX_SS] >= 0 else None,
        "control_energy": float(acc[ENERGY]),
        "max_abs_tau": float(acc[MAX_TAU]),
        "tau_variation": float(acc[TV] / duration) if duration > 0 else None,
    }


def metrics_of_samples(
    t: np.ndarray, e: np.ndarray, tau: np.ndarray, ss_from: float
) -> dict[str, float | None]:
    """The same metrics from sampled arrays (used on traces and in tests)."""
    acc = new_accumulator()
    for i in range(t.shape[0]):
        accumulate(acc, float(t[i]), float(e[i]), float(tau[i]), ss_from)
    return finalize(acc, float(t[0]))
