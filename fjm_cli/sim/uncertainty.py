"""The arrays of ``fjm_cli.plants.uncertainty`` made from an experiment's uncertainty section.

The compiled loop reads only arrays; this is where the experiment file's sections become them
(parameter and torque terms, per-joint terms of a chain, and the per-step noise and random
torques, streamed in chunks so that memory stays bounded).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from fjm_cli.plants.uncertainty import DRIFT, PARAMS, RAMP, SINE, STEP

if TYPE_CHECKING:
    from fjm_cli.io.config import (
        Disturbances,
        Experiment,
        Friction,
        ParameterUncertainty,
        RandomTorque,
    )


def param_terms(pu: ParameterUncertainty, fields: tuple[str, ...] = PARAMS) -> np.ndarray:
    """The rows of ``param_terms`` for the variations in ``pu``; the parameter column is the
    index in ``fields`` (PARAMS for the single link, chain.LINK_FIELDS for a chain's link)."""
    rows: list[list[float]] = []
    for which, name in enumerate(fields):
        var = getattr(pu, name)
        if var is None:
            continue
        if var.drift is not None:
            rows.append([which, DRIFT, var.drift.amplitude, var.drift.frequency, var.drift.phase])
        rows += [[which, STEP, s.time, s.change, 0.0] for s in var.steps]
        rows += [[which, RAMP, r.start, r.stop, r.change] for r in var.ramps]
    return np.array(rows, dtype=np.float64).reshape(-1, 5)


def disturbance_terms(dist: Disturbances) -> np.ndarray:
    """The rows of ``torque_terms`` for the deterministic torques in ``dist``."""
    rows: list[list[float]] = []
    for ch, name in enumerate(("link", "motor")):
        d = getattr(dist, name)
        if d is None:
            continue
        rows += [[ch, SINE, s.amplitude, s.frequency, s.phase] for s in d.sines]
        rows += [[ch, STEP, s.time, s.value, 0.0] for s in d.steps]
    return np.array(rows, dtype=np.float64).reshape(-1, 5)


def friction_rows(fr: Friction | None, joint: int = 0) -> list[list[float]]:
    """The rows of ``friction`` for the section ``fr`` acting on ``joint``."""
    rows: list[list[float]] = []
    for ch, name in enumerate(("link", "motor")):
        f = getattr(fr, name) if fr is not None else None
        if f is not None and (f.viscous > 0.0 or f.coulomb > 0.0):
            rows.append([joint, ch, f.viscous, f.coulomb, f.velocity])
    return rows


def friction_terms(exp: Experiment) -> np.ndarray:
    """The ``friction`` array of an experiment: the shared section on every joint, then each
    joint's own (``uncertainty.links``)."""
    unc = exp.uncertainty
    rows = [r for i in range(exp.n_joints) for r in friction_rows(unc.friction, i)]
    for i, lu in enumerate(unc.links or []):
        rows += friction_rows(lu.friction, i)
    return np.array(rows, dtype=np.float64).reshape(-1, 5)


def torque_terms(exp: Experiment) -> np.ndarray:
    return disturbance_terms(exp.uncertainty.disturbances)


def per_joint(
    exp: Experiment, shared: np.ndarray, own: list[np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """(terms, joint of each row): ``shared`` on every joint, then ``own[i]`` on joint i."""
    n = exp.n_joints
    blocks = [shared] * n + own
    joints = [i for i in range(n) for _ in range(shared.shape[0])]
    joints += [i for i, t in enumerate(own) for _ in range(t.shape[0])]
    terms = np.concatenate(blocks) if blocks else np.zeros((0, 5))
    return np.ascontiguousarray(terms.reshape(-1, 5)), np.array(joints, dtype=np.int64)


def random_channels(exp: Experiment) -> list[tuple[int, RandomTorque, int]]:
    """(column of ``held``, the random torque, its seed) per random torque. The single link
    has columns 4 (link) and 5 (motor); a chain of n joints 4n + 2i (link) and 4n + 2i + 1
    (motor) of joint i, where a torque shared by every joint draws with seed + i."""
    unc = exp.uncertainty
    n = exp.n_joints
    out = []
    for ch, name in enumerate(("link", "motor")):
        d = getattr(unc.disturbances, name)
        if d is not None and d.random is not None:
            out += [(4 * n + 2 * i + ch, d.random, d.random.seed + i) for i in range(n)]
        for i, lu in enumerate(unc.links or []):
            d = getattr(lu.disturbances, name)
            if d is not None and d.random is not None:
                out.append((4 * n + 2 * i + ch, d.random, d.random.seed))
    return out


def noise_std(exp: Experiment) -> np.ndarray | None:
    """The noise std of each measured state (4n), or None."""
    noise = exp.uncertainty.noise
    if noise is None:
        return None
    std = np.asarray(noise.std, dtype=np.float64)
    return np.tile(std, exp.n_joints) if std.shape[0] == 4 else std


def band_limited(n: int, std: float, bandwidth: float, dt: float, seed: int) -> np.ndarray:
    """Stationary first-order Gauss-Markov sequence: x_{k+1} = a x_k + sqrt(1 - a^2) std w_k,
    a = exp(-bandwidth dt): white noise through a low-pass with corner ``bandwidth`` [rad/s]."""
    rng = np.random.default_rng(seed)
    a = math.exp(-bandwidth * dt)
    w = rng.standard_normal(n) * std * math.sqrt(1.0 - a * a)
    x = np.empty(n)
    x[0] = std * rng.standard_normal()
    for k in range(1, n):  # a short linear recursion; scipy.signal.lfilter would also do
        x[k] = a * x[k - 1] + w[k]
    return x


class HeldStream:
    """The rows of ``held_signals(exp)`` chunk by chunk, the same numbers to the last bit, in
    memory bounded by the chunk: each random sequence comes from its own generator, drawn in
    order. A band-limited sequence starts at a value drawn after its n innovations, so a first
    pass draws (and discards) them in chunks to reach it. Columns: the noise on the 4n
    measured states, then the (link, motor) torques of each joint (``random_channels``)."""

    CHUNK = 65_536

    def __init__(self, exp: Experiment) -> None:
        unc = exp.uncertainty
        self.n = exp.simulation.n_steps + 1
        self.dt = exp.simulation.dt
        self.width = 6 * exp.n_joints
        self.std = noise_std(exp)
        self.next = 0
        self.rng_noise = np.random.default_rng(unc.noise.seed) if unc.noise else None
        self.streams = []
        for col, r, seed in random_channels(exp):
            warm = np.random.default_rng(seed)
            for start in range(0, self.n, self.CHUNK):
                warm.standard_normal(min(self.CHUNK, self.n - start))
            x0 = r.std * warm.standard_normal()
            a = math.exp(-r.bandwidth * self.dt)
            self.streams.append(
                [col, np.random.default_rng(seed), a, r.std, math.sqrt(1.0 - a * a), x0]
            )

    def rows(self, k0: int, k1: int) -> np.ndarray:
        """Rows k0..k1 inclusive; calls must come in order (k0 = the previous k1 + 1)."""
        if k0 != self.next:
            raise ValueError(f"held rows asked out of order ({k0}, expected {self.next})")
        m = k1 - k0 + 1
        out = np.zeros((m, self.width))
        if self.std is not None:
            nn = self.std.shape[0]
            out[:, :nn] = self.rng_noise.standard_normal((m, nn)) * self.std
        for st in self.streams:
            col_index, rng, a, std, root, x = st
            w = rng.standard_normal(m) * std * root  # the products of band_limited, in order
            col = out[:, col_index]
            start = 0
            if k0 == 0:
                col[0] = x
                start = 1
            for i in range(start, m):  # the recursion of band_limited, continued
                x = a * x + w[i]
                col[i] = x
            st[5] = x
        self.next = k1 + 1
        return out


def has_held_signals(exp: Experiment) -> bool:
    """Whether the run draws per-step random signals (noise or random torques)."""
    return exp.uncertainty.noise is not None or bool(random_channels(exp))


def held_signals(exp: Experiment) -> np.ndarray:
    """The per-step held values (N + 1, 6n), or an empty (0, 6n) array when there are none."""
    width = 6 * exp.n_joints
    if not has_held_signals(exp):
        return np.zeros((0, width))
    n = exp.simulation.n_steps + 1
    held = np.zeros((n, width))
    std = noise_std(exp)
    if std is not None:
        rng = np.random.default_rng(exp.uncertainty.noise.seed)
        held[:, : std.shape[0]] = rng.standard_normal((n, std.shape[0])) * std
    for col, r, seed in random_channels(exp):
        held[:, col] = band_limited(n, r.std, r.bandwidth, exp.simulation.dt, seed)
    return held
