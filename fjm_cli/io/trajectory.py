"""References beyond a sine, as the rows of a piecewise polynomial (``core.reference``):
point-to-point moves, and recorded trajectories fitted by a smoothing spline.

No numba here; scipy is imported only to fit a trajectory.
"""

from __future__ import annotations

import csv
import hashlib
from pathlib import Path

import numpy as np

# s(x) = 126 x^5 - 420 x^6 + 540 x^7 - 315 x^8 + 70 x^9 on [0, 1]: s(0) = 0, s(1) = 1 and its
# derivatives 1..4 vanish at both ends (the lowest-degree such polynomial)
SMOOTHSTEP = np.array([0, 0, 0, 0, 0, 126, -420, 540, -315, 70], dtype=np.float64)
MIN_SAMPLES = 12  # a degree-5 spline needs more samples than coefficients per piece
MAX_SAMPLES = 200_000
DEGREE = 5


def move_rows(start: float, target: float, move: float, dwell: float, t0: float,
              repeat: int) -> np.ndarray:  # fmt: skip
    """Rows [t_i, a_0..a_9]: hold ``start`` until t0, then ``repeat`` moves of duration
    ``move`` (start -> target, back, ...), each followed by a hold of ``dwell``."""
    rows = []
    q_from, q_to, t = start, target, t0
    if t0 > 0:
        rows.append([0.0, start, *[0.0] * 9])
    for _ in range(repeat):
        d = q_to - q_from
        scale = d * SMOOTHSTEP / move ** np.arange(10)  # s((t - t_i)/T) in powers of t - t_i
        rows.append([t, q_from + scale[0], *scale[1:]])
        t += move
        rows.append([t, q_to, *[0.0] * 9])  # the dwell (and the hold after the last move)
        t += dwell
        q_from, q_to = q_to, q_from
    # a zero dwell leaves two rows of one time: keep the later (the next move)
    out = [r for i, r in enumerate(rows) if i + 1 == len(rows) or rows[i + 1][0] > r[0]]
    return np.asarray(out, dtype=np.float64)


def moves(start: float, target: float, move: float, dwell: float, t0: float,
          repeat: int) -> list[tuple[float, float, float, float]]:  # fmt: skip
    """(t_start, t_end_of_dwell, q_from, q_to) of every move, for the step metrics."""
    out, q_from, q_to, t = [], start, target, t0
    for _ in range(repeat):
        out.append((t, t + move + dwell, q_from, q_to))
        t += move + dwell
        q_from, q_to = q_to, q_from
    return out


_READ: dict[tuple, tuple[np.ndarray, np.ndarray, str]] = {}  # the last few files read


def read_samples(path: str | Path, column: int) -> tuple[np.ndarray, np.ndarray, str]:
    """(time, angle, sha256) of a trajectory CSV; a ValueError of one line otherwise. A first
    line that is not numbers is a header. Validating, checking the run's span and building
    the loop each ask for the file: it is read once per (path, column, mtime, size)."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError:
        return _read_samples(p, column)  # its own one-line error
    key = (str(p.resolve()), column, st.st_mtime_ns, st.st_size)
    if key not in _READ:
        if len(_READ) >= 4:
            _READ.pop(next(iter(_READ)))
        t, q, sha = _read_samples(p, column)
        t.flags.writeable = q.flags.writeable = False
        _READ[key] = (t, q, sha)
    return _READ[key]


def _read_samples(p: Path, column: int) -> tuple[np.ndarray, np.ndarray, str]:
    try:
        raw = p.read_bytes()
    except OSError as err:
        raise ValueError(f"{p}: cannot be read ({err.strerror or err})") from None
    if len(raw) > 32 * 2**20:
        raise ValueError(f"{p}: larger than 32 MiB")
    try:
        text = raw.decode()
    except UnicodeDecodeError:
        raise ValueError(f"{p}: not a text (CSV) file") from None
    lines = [row for row in csv.reader(text.splitlines()) if row and any(c.strip() for c in row)]
    if lines and not _numeric(lines[0]):
        lines = lines[1:]
    if len(lines) > MAX_SAMPLES:
        raise ValueError(f"{p}: more than {MAX_SAMPLES} samples")
    t, q = [], []
    for n, row in enumerate(lines):
        if len(row) <= column:
            raise ValueError(f"{p}: row {n + 1} has no column {column} (time is column 0)")
        try:
            t.append(float(row[0]))
            q.append(float(row[column]))
        except ValueError:
            raise ValueError(f"{p}: row {n + 1} is not numbers") from None
    t_a, q_a = np.asarray(t), np.asarray(q)
    if t_a.size < MIN_SAMPLES:
        raise ValueError(f"{p}: {t_a.size} samples; a trajectory needs at least {MIN_SAMPLES}")
    if not (np.all(np.isfinite(t_a)) and np.all(np.isfinite(q_a))):
        bad = int(np.flatnonzero(~(np.isfinite(t_a) & np.isfinite(q_a)))[0])
        raise ValueError(f"{p}: row {bad + 1} holds NaN or inf")
    if np.any(np.diff(t_a) <= 0):
        bad = int(np.flatnonzero(np.diff(t_a) <= 0)[0])
        raise ValueError(
            f"{p}: time does not increase at row {bad + 2} ({float(t_a[bad + 1])!r} s)"
        )
    return t_a, q_a, hashlib.sha256(raw).hexdigest()


def _numeric(row: list[str]) -> bool:
    try:
        [float(c) for c in row]
    except ValueError:
        return False
    return True


def spline_rows(t: np.ndarray, q: np.ndarray, smoothing: float) -> np.ndarray:
    """Rows [t_i, a_0..a_5] of the degree-5 smoothing spline of (t, q) (FITPACK's ``splrep``,
    s = ``smoothing``: 0 interpolates); C^4, so the laws' derivatives up to the 4th exist."""
    from scipy.interpolate import PPoly, splrep

    pp = PPoly.from_spline(splrep(t, q, k=DEGREE, s=smoothing))
    x, c = pp.x, pp.c  # c[m, i]: the coefficient of (t - x_i)^(k - m)
    keep = np.flatnonzero(np.diff(x) > 0)  # drop the empty intervals of repeated knots
    rows = np.empty((keep.size, DEGREE + 2))
    rows[:, 0] = x[keep]
    rows[:, 1:] = c[::-1, keep].T
    if not np.all(np.isfinite(rows)):
        raise ValueError("the spline fit of the trajectory is not finite")
    return rows


class StepMeter:
    """Step metrics of point-to-point moves from the recorded samples, chunk by chunk (memory
    stays bounded): per move, y = (q_l - q_from) / (q_to - q_from) over the move and its dwell;
    ``overshoot`` = max(0, max y - 1) [%], ``rise_time`` from y = 0.1 to y = 0.9 [s],
    ``settling_time`` from the move's start until y stays within 2 % of 1 [s] (null if it
    does not by the dwell's end). The worst move is reported; times have the resolution of
    the recorded samples."""

    def __init__(self, windows: list[tuple[float, float, float, float]]) -> None:
        self.windows = windows
        n = len(windows)
        self.peak = np.full(n, -np.inf)
        self.t10 = np.full(n, np.nan)
        self.t90 = np.full(n, np.nan)
        self.out_until = np.full(n, np.nan)  # the first sample after the last one outside 2 %
        self.last_inside = np.zeros(n, dtype=bool)
        self.seen = np.zeros(n, dtype=bool)
        self.pending = np.zeros(n, dtype=bool)

    def feed(self, t: np.ndarray, q: np.ndarray) -> None:
        for i, (t0, t1, q0, q1) in enumerate(self.windows):
            m = (t >= t0) & (t <= t1)
            if not m.any():
                continue
            ts, y = t[m], (q[m] - q0) / (q1 - q0)
            self.seen[i] = True
            self.peak[i] = max(self.peak[i], float(y.max()))
            for level, store in ((0.1, self.t10), (0.9, self.t90)):
                if np.isnan(store[i]) and (y >= level).any():
                    store[i] = ts[np.argmax(y >= level)]
            inside = np.abs(y - 1.0) <= 0.02
            if self.pending[i] and inside[0]:  # the band was left at the end of the last chunk
                self.out_until[i] = ts[0]
            self.pending[i] = False
            if (~inside).any():
                last = int(np.flatnonzero(~inside)[-1])
                if last + 1 < ts.size:
                    self.out_until[i] = ts[last + 1]
                else:
                    self.pending[i] = True
            self.last_inside[i] = bool(inside[-1])

    def metrics(self) -> dict[str, float | None]:
        if not self.seen.all():
            return {"overshoot": None, "rise_time": None, "settling_time": None}
        t0 = np.array([w[0] for w in self.windows])
        settle = np.where(self.last_inside, np.where(np.isnan(self.out_until), t0,
                          self.out_until) - t0, np.nan)  # fmt: skip
        rise = self.t90 - self.t10
        return {
            "overshoot": float(100.0 * max(0.0, float(self.peak.max()) - 1.0)),
            "rise_time": None if np.isnan(rise).any() else float(rise.max()),
            "settling_time": None if np.isnan(settle).any() else float(settle.max()),
        }
