"""Small compiled parts that several controllers share."""

from __future__ import annotations

import numpy as np

from fjm_cli.core.jit import jit


@jit
def norm_at(z: np.ndarray, offset: int, n: int) -> float:
    s = 0.0
    for i in range(n):
        s += z[offset + i] * z[offset + i]
    return np.sqrt(s)


@jit
def dot_at(z: np.ndarray, offset: int, phi: np.ndarray) -> float:
    s = 0.0
    for j in range(phi.shape[0]):
        s += z[offset + j] * phi[j]
    return s
