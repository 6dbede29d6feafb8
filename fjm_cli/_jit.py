"""The one compilation policy for the numerical core.

``error_model="numpy"`` drops Python's zero-division checks: inf/nan propagate and are caught
as divergence. No fast-math: results keep strict IEEE semantics (no FMA contraction, which
would make the low digits depend on the processor).
"""

from numba import njit

jit = njit(cache=True, error_model="numpy")
