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
    """sum_j z[offset + j] phi[j], in order. The indices are unsigned: numba then adds no
    negative-index wraparound to each access, which LLVM cannot remove when the offset is
    known only at run time (a chain joint's)."""
    s = 0.0
    off = np.uint64(offset)
    for j in range(np.uint64(phi.shape[0])):
        s += z[off + j] * phi[j]
    return s
