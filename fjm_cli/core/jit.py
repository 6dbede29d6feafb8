"""The one compilation policy for the numerical core.

``error_model="numpy"`` drops Python's zero-division checks: inf/nan propagate and are caught
as divergence. No fast-math: results keep strict IEEE semantics (no FMA contraction, which
would make the low digits depend on the processor).
"""

import hashlib
import os
import warnings
from pathlib import Path

import numba
from numba import njit
from numba.core.errors import NumbaIRAssumptionWarning

# numba's cache checks only the file that defines a function, so a loop cached from an old
# version of a module it calls would run stale code. Key the cache on every core source: the
# cache lives in a folder named by a hash of every module of the numerical packages
# (CORE_PACKAGES: all that compiled code may import), so any edit of one of them compiles
# afresh. The folder is FJM_CACHE_DIR, else NUMBA_CACHE_DIR, else ~/.cache/fjm. A plugin's own
# source keys its compiled type (fjm_cli.controllers.plugin_types).
CORE_PACKAGES = ("core", "plants", "controllers", "loops")


def core_sources() -> list[Path]:
    """Every source file of the numerical packages, in a fixed order."""
    root = Path(__file__).resolve().parent.parent
    return sorted(p for pkg in CORE_PACKAGES for p in (root / pkg).rglob("*.py"))


def core_digest() -> str:
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256(numba.__version__.encode())
    for path in core_sources():
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    base = os.environ.get("FJM_CACHE_DIR") or os.environ.get("NUMBA_CACHE_DIR")
    root = Path(base) if base else Path.home() / ".cache" / "fjm"
    return root / f"numba-{core_digest()}"


numba.config.CACHE_DIR = str(cache_dir())
# inlining the controller into the loop trips a pedantic SSA check; the code is correct
warnings.filterwarnings("ignore", category=NumbaIRAssumptionWarning)

jit = njit(cache=True, error_model="numpy")

# For the closed-loop right-hand side, called four times per RK4 step: inlined at numba-IR level
# into its callers (the loop ran about 30 % faster than with a call, measured with jit_loop
# below too), at the price of a longer first compilation.
jit_inline = njit(cache=True, error_model="numpy", inline="always")

# The RK4 loop (loops.rk4._run_steps) and everything it calls: compiled without numba's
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

# The batched loop (fjm_cli.loops.batched) vectorises across sweep points only when LLVM knows that
# its arrays do not overlap; numba can say so with the private ``noalias`` flag (its parallel
# backend sets it for the kernels it generates), which marks every array pointer of the
# function noalias. The batched loop's arrays are separate allocations by construction
# (``batch.run_batch``). Measured: 1.7x faster with it, the same bits. Without the flag (a
# numba that drops it) the batched loop compiles as jit_loop, slower but the same bits.
try:
    from numba.core.compiler import Flags
    from numba.core.cpu import CPUTargetOptions
    from numba.core.options import TargetOptions

    if isinstance(getattr(Flags, "noalias", None), property) and _HAS_NRT_OPTION:
        if not hasattr(CPUTargetOptions, "noalias"):
            CPUTargetOptions.noalias = TargetOptions.Mapping("noalias")
        HAS_NOALIAS = True
    else:
        HAS_NOALIAS = False
except ImportError:
    HAS_NOALIAS = False
jit_batch = (
    njit(cache=True, error_model="numpy", _nrt=False, noalias=True) if HAS_NOALIAS else jit_loop
)
