"""The statistics of a campaign: rates with Wilson intervals, quantiles with bootstrap
intervals, paired win rates and Wilcoxon signed-rank tests with Holm's correction.

A failed run (diverged, or a metric that is not finite) counts as worse than every finite
value: its metric is +inf, so that medians and quantiles are taken over every draw and a
controller that fails often cannot look good by the draws it survives.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np

Z95 = 1.959963984540054  # the 97.5 % point of the standard normal


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson's score interval of a binomial proportion (Wilson 1927): the p with
    |k - n p| <= z sqrt(n p (1 - p)); (0, 1) when n = 0."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def quantile(values: np.ndarray, q: float, axis: int = -1) -> np.ndarray:
    """The q-quantile as a sample value (the inverse of the empirical CDF), so that failures
    (+inf) are never interpolated against finite values."""
    return np.quantile(values, q, axis=axis, method="inverted_cdf")


def quantile_ci(
    values: np.ndarray, q: float, confidence: float = 0.95, resamples: int = 2000, seed: int = 0
) -> tuple[float, float, float]:
    """(estimate, low, high): the q-quantile and its percentile-bootstrap interval
    (``scipy.stats.bootstrap``, resampling the draws). An end of the interval that falls on
    failures is +inf."""
    from scipy.stats import bootstrap

    x = np.asarray(values, dtype=float)
    est = float(quantile(x, q))
    if x.size < 2 or np.all(x == x[0]):
        return est, est, est
    with warnings.catch_warnings(), np.errstate(invalid="ignore"):
        warnings.simplefilter("ignore")
        res = bootstrap(
            (x,),
            lambda a, axis: quantile(a, q, axis=axis),
            confidence_level=confidence,
            n_resamples=resamples,
            method="percentile",
            random_state=np.random.default_rng(seed),
        )
    lo, hi = (float(v) for v in (res.confidence_interval.low, res.confidence_interval.high))
    return est, (math.inf if math.isnan(lo) else lo), (math.inf if math.isnan(hi) else hi)


def paired(a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
    """A against B on the same draws (lower is better): A's win rate (ties count half) and
    the two-sided Wilcoxon signed-rank p-value of the differences (two failures are a tie)."""
    from scipy.stats import wilcoxon

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    both = np.isinf(a) & np.isinf(b)
    with np.errstate(invalid="ignore"):
        d = np.where(both, 0.0, a - b)
    wins = float(np.mean(d < 0) + 0.5 * np.mean(d == 0)) if d.size else math.nan
    if not np.any(d != 0):
        p = 1.0
    else:
        # ranks of |d|: a failure against a finite value is the largest difference
        finite = np.abs(d[np.isfinite(d)])
        big = (finite.max() if finite.size else 1.0) * 2 + 1
        nonzero = np.clip(d[d != 0], -big, big)  # Wilcoxon's own rule: ties at zero drop out
        with warnings.catch_warnings():  # (done here: older scipy goes approximate with zeros)
            warnings.simplefilter("ignore")
            p = float(wilcoxon(nonzero).pvalue)
    return {"n": int(d.size), "win_rate": wins, "p": p}


def holm(pvalues: list[float]) -> list[float]:
    """Holm's step-down adjustment (Holm 1979): the k-th smallest of m p-values becomes
    max over j <= k of min(1, (m - j + 1) p_(j))."""
    m = len(pvalues)
    order = sorted(range(m), key=lambda i: pvalues[i])
    out = [0.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * pvalues[i]))
        out[i] = running
    return out
