"""Desired link trajectories q_ld(t) with analytic derivatives up to the 4th.

Every kind is encoded as a ``Reference`` tuple so the compiled loop can branch on ``kind``.
To add a kind: a constant below, a branch in ``reference_derivatives``, a pydantic model.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fjm_cli.core.jit import jit

SINE = 0  # sum of sines: q_ld = offset + sum_i A_i sin(w_i t + phi_i)  ("sine" is one term)
PIECEWISE = 1  # piecewise polynomial: row i = [t_i, a_0..a_d], q_ld = sum_j a_j (t - t_i)^j
# on [t_i, t_{i+1}) (the first row also before t_1, the last beyond): point-to-point moves, and
# the smoothing spline of a recorded trajectory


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


def piecewise(rows: np.ndarray) -> Reference:
    """A PIECEWISE reference from rows [t_i, a_0, ..., a_d] with t_i increasing."""
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    if rows.ndim != 2 or rows.shape[1] < 2 or np.any(np.diff(rows[:, 0]) <= 0):
        raise ValueError("rows must be [t_i, a_0..a_d] with increasing t_i")
    return Reference(PIECEWISE, rows, 0.0)


@jit
def _piecewise(t: float, rows: np.ndarray) -> tuple[float, float, float, float, float]:
    """The polynomial of the segment holding t and its derivatives 1..4 (Horner's scheme
    carried to the derivatives, as in Numerical Recipes' ddpoly)."""
    lo, hi = 0, rows.shape[0] - 1
    while lo < hi:  # the last segment that starts at or before t
        mid = (lo + hi + 1) // 2
        if rows[mid, 0] <= t:
            lo = mid
        else:
            hi = mid - 1
    x = t - rows[lo, 0]
    d0 = d1 = d2 = d3 = d4 = 0.0
    for j in range(rows.shape[1] - 1, 0, -1):
        d4 = d4 * x + d3
        d3 = d3 * x + d2
        d2 = d2 * x + d1
        d1 = d1 * x + d0
        d0 = d0 * x + rows[lo, j]
    return d0, d1, 2.0 * d2, 6.0 * d3, 24.0 * d4


@jit
def reference_derivatives(
    t: float, kind: int, terms: np.ndarray, offset: float
) -> tuple[float, float, float, float, float]:
    """(q_ld, dq_ld, d2q_ld, d3q_ld, d4q_ld) at t."""
    r = (offset, 0.0, 0.0, 0.0, 0.0)
    if kind == PIECEWISE:
        p = _piecewise(t, terms)
        return offset + p[0], p[1], p[2], p[3], p[4]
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


def stage_data(ref: Reference, h: float) -> np.ndarray:
    """The ``rot`` argument of ``reference_stages``: the half-step rotations of the sine
    terms, or for a PIECEWISE reference h / 2 in rot[0, 0]."""
    if ref.kind == PIECEWISE:
        return np.array([[0.5 * h, 0.0]])
    return half_step_rotations(ref.terms, h)


@jit
def reference_stages(
    t: float, kind: int, terms: np.ndarray, offset: float, rot: np.ndarray
) -> tuple[tuple, tuple, tuple]:
    """The derivatives of ``reference_derivatives`` at the RK4 stage times t, t + h/2, t + h.

    The sines at t + h/2 and t + h follow from those at t by the angle-addition formulas with
    ``rot = half_step_rotations(terms, h)``: exact up to rounding, with one sin and one cos per
    term and step instead of one of each per stage."""
    r0 = r1 = r2 = (offset, 0.0, 0.0, 0.0, 0.0)
    if kind == PIECEWISE:
        half = rot[0, 0]
        return (
            reference_derivatives(t, kind, terms, offset),
            reference_derivatives(t + half, kind, terms, offset),
            reference_derivatives(t + 2.0 * half, kind, terms, offset),
        )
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
