"""The one compilation policy for the numerical core.

``error_model="numpy"`` drops Python's zero-division checks: inf/nan propagate and are caught
as divergence. No fast-math: results keep strict IEEE semantics (no FMA contraction, which
would make the low digits depend on the processor).
"""

from numba import njit

jit = njit(cache=True, error_model="numpy")

# For the closed-loop right-hand side, called four times per RK4 step: inlined at numba-IR level
# into its callers (the loop ran about 30 % faster than with a call, measured with jit_loop
# below too), at the price of a longer first compilation.
jit_inline = njit(cache=True, error_model="numpy", inline="always")

# The RK4 loop (closed_loop.run_steps) and everything it calls: compiled without numba's
# reference-counted memory management (NRT). Arrays then come in without a meminfo and no call
# in the loop touches an atomic reference count; with NRT those counts took about 60 % of the
# loop's time (perf, measured), even with the right-hand side inlined. The price: nothing called
# from the loop may allocate (no np.empty, no lists: numba refuses to compile them here); its
# scratch arrays come from Python. ``_nrt`` is a private numba option, so a test checks that the
# loop gives bit-identical results to the same source compiled with NRT.
# Should a numba release drop the option, the loop falls back to the NRT build (slower, same bits).
try:
    from numba.core.cpu import CPUTargetOptions

    _HAS_NRT_OPTION = hasattr(CPUTargetOptions, "_nrt")
except ImportError:
    _HAS_NRT_OPTION = False
jit_loop = njit(cache=True, error_model="numpy", _nrt=False) if _HAS_NRT_OPTION else jit
