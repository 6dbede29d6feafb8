"""Desired link trajectories q_ld(t) with analytic derivatives up to the 4th.

Every kind is encoded as a ``Reference`` tuple so the compiled loop can branch on ``kind``.
To add a kind: a constant below, a branch in ``reference_derivatives``, a pydantic model.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fjm_cli.core.jit import jit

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
def _add_sine(r: tuple, a: float, w: float, s: float, c: float) -> tuple:
    """r + the derivatives 0..4 of a sin(w t + phi), given s = sin(w t + phi), c = cos(...)."""
    w2 = w * w
    return (
        r[0] + a * s,
        r[1] + a * w * c,
        r[2] - a * w2 * s,
        r[3] - a * w2 * w * c,
        r[4] + a * w2 * w2 * s,
    )


@jit
def reference_derivatives(
    t: float, kind: int, terms: np.ndarray, offset: float
) -> tuple[float, float, float, float, float]:
    """(q_ld, dq_ld, d2q_ld, d3q_ld, d4q_ld) at t."""
    r = (offset, 0.0, 0.0, 0.0, 0.0)
    if kind == SINE:
        for i in range(terms.shape[0]):
            a, w, ph = terms[i, 0], terms[i, 1], terms[i, 2]
            r = _add_sine(r, a, w, np.sin(w * t + ph), np.cos(w * t + ph))
    return r


@jit
def half_step_rotations(terms: np.ndarray, h: float) -> np.ndarray:
    """(sin(w h / 2), cos(w h / 2)) per term, for ``reference_stages``."""
    rot = np.empty((terms.shape[0], 2))
    for i in range(terms.shape[0]):
        rot[i, 0] = np.sin(0.5 * terms[i, 1] * h)
        rot[i, 1] = np.cos(0.5 * terms[i, 1] * h)
    return rot


@jit
def reference_stages(
    t: float, kind: int, terms: np.ndarray, offset: float, rot: np.ndarray
) -> tuple[tuple, tuple, tuple]:
    """The derivatives of ``reference_derivatives`` at the RK4 stage times t, t + h/2, t + h.

    The sines at t + h/2 and t + h follow from those at t by the angle-addition formulas with
    ``rot = half_step_rotations(terms, h)``: exact up to rounding, with one sin and one cos per
    term and step instead of one of each per stage."""
    r0 = r1 = r2 = (offset, 0.0, 0.0, 0.0, 0.0)
    if kind == SINE:
        for i in range(terms.shape[0]):
            a, w, ph = terms[i, 0], terms[i, 1], terms[i, 2]
            s0, c0 = np.sin(w * t + ph), np.cos(w * t + ph)
            sr, cr = rot[i, 0], rot[i, 1]
            s1, c1 = s0 * cr + c0 * sr, c0 * cr - s0 * sr
            s2, c2 = s1 * cr + c1 * sr, c1 * cr - s1 * sr
            r0 = _add_sine(r0, a, w, s0, c0)
            r1 = _add_sine(r1, a, w, s1, c1)
            r2 = _add_sine(r2, a, w, s2, c2)
    return r0, r1, r2


def evaluate(ref: Reference, t: float) -> tuple[float, float, float, float, float]:
    return reference_derivatives(float(t), ref.kind, ref.terms, ref.offset)
