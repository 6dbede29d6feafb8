"""Desired link trajectories q_ld(t) with analytic derivatives up to the 4th.

Every kind is encoded as a ``Reference`` tuple so the compiled loop can branch on ``kind``.
To add a kind: a constant below, a branch in ``reference_derivatives``, a pydantic model.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fjm_cli._jit import jit

SINE = 0  # sum of sines: q_ld = offset + sum_i A_i sin(w_i t + phi_i)  ("sine" is one term)


class Reference(NamedTuple):
    kind: int
    terms: np.ndarray  # (n, 3): amplitude [rad], frequency [rad/s], phase [rad] per term
    offset: float  # [rad]


def sine(amplitude: float, frequency: float, phase: float = 0.0, offset: float = 0.0) -> Reference:
    """q_ld = amplitude * sin(frequency * t + phase) + offset."""
    return multisine([amplitude], [frequency], [phase], offset)


def multisine(
    amplitudes: list[float], frequencies: list[float], phases: list[float], offset: float = 0.0
) -> Reference:
    a = np.asarray(amplitudes, dtype=np.float64)
    w = np.asarray(frequencies, dtype=np.float64)
    ph = np.asarray(phases, dtype=np.float64)
    if not (a.shape == w.shape == ph.shape) or a.ndim != 1:
        raise ValueError("amplitudes, frequencies and phases must be 1-D and of equal length")
    return Reference(SINE, np.ascontiguousarray(np.stack([a, w, ph], axis=1)), float(offset))


@jit
def reference_derivatives(
    t: float, kind: int, terms: np.ndarray, offset: float
) -> tuple[float, float, float, float, float]:
    """(q_ld, dq_ld, d2q_ld, d3q_ld, d4q_ld) at t."""
    r0, r1, r2, r3, r4 = offset, 0.0, 0.0, 0.0, 0.0
    if kind == SINE:
        for i in range(terms.shape[0]):
            a, w, ph = terms[i, 0], terms[i, 1], terms[i, 2]
            s = np.sin(w * t + ph)
            c = np.cos(w * t + ph)
            r0 += a * s
            r1 += a * w * c
            r2 -= a * w * w * s
            r3 -= a * w * w * w * c
            r4 += a * w * w * w * w * s
    return r0, r1, r2, r3, r4


def evaluate(ref: Reference, t: float) -> tuple[float, float, float, float, float]:
    return reference_derivatives(float(t), ref.kind, ref.terms, ref.offset)
