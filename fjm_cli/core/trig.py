"""fjm's own sine and cosine of the state's angles: the same bits in the scalar and batched loops.

The batched loops (``loops.batched``, ``loops.batched_chain``) must give every point the bits of
its scalar run. With libm's ``sin`` that forced one library call per point and stage, which LLVM
cannot vectorise (19 % of a 64-point paper-CNN batch in perf). These functions are plain
arithmetic, so LLVM vectorises them across points, and the scalar loop calls the very same
operations. Without fast-math (``core.jit``) nothing is contracted or reordered: the bits do not
depend on the vector width.

``sincos_core(x)`` holds for |x| <= LIMIT:

- reduction x = n pi/2 + r, n = rint(2 x / pi), with pi/2 split into PIO2_1 + PIO2_2 + PIO2_3
  (33, 33 and 53 significant bits): n PIO2_1 and n PIO2_2 are exact for |n| < 2^20, and two
  error-free sums (TwoSum, Knuth) keep r = hi + lo to 119 bits of pi/2 (enough next to every
  multiple of pi/2 below LIMIT, where r is smallest: the tests check those arguments);
- sin r and cos r by their Taylor series to r^17 and r^16 on |r| <= pi/4 (the first omitted
  terms are below 1e-19 and 3e-18 relative), plus the first-order effect of lo;
- the quadrant n mod 4 picks +-sin r or +-cos r.

Measured against long double (``tests/test_trig.py``): under one unit in the last place, and
sin(-x) = -sin(x), cos(-x) = cos(x) bit for bit. ``fsin``, ``fcos`` and ``fsincos`` fall back
to libm beyond LIMIT (and for inf and nan); the batched loops run ``sincos_core`` over all
points, then redo the few points beyond LIMIT with libm (``sin_fixup``, ``cos_fixup``), which
gives each point the bits of the scalar functions.

``fsincos``, ``fsin`` and ``fcos`` are compiled once per signature (and cached) and inlined by
LLVM (``core.jit.jit_llvm_inline``): inlined at numba-IR level, as before 2026-12-24, numba
typed their some 300 statements again at each of the 5-8 call sites of a chain kind. The chain's
plant and laws keep IR-level copies, ``fsincos_ir`` and ``fsin_ir``: with LLVM's inlining in
the plant, the chain's PD loop ran 1.37x slower (alternations, docs/speed.md). The other
functions are inlined at numba-IR level.
"""

import numpy as np

from fjm_cli.core.jit import jit_inline, jit_llvm_inline

LIMIT = 8192.0  # |x| up to here takes the reduction below; n <= 5216 < 2^20
TWO_OVER_PI = 0.6366197723675814
PIO2_1 = 1.5707963267341256  # 0x1.921fb544p+0: pi/2 to 33 bits
PIO2_2 = 6.077100506303966e-11  # 0x1.0b4611a6p-34: the next 33 bits
PIO2_3 = 2.0222662487959506e-21  # 0x1.3198a2e037073p-69: the next 53 (rounded)

# 1/k! for the odd (sine) and even (cosine) Taylor terms, rounded to double
S3, S5, S7, S9 = -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362880.0
S11, S13 = -2.505210838544172e-08, 1.6059043836821613e-10
S15, S17 = -7.647163731819816e-13, 2.8114572543455206e-15
C4, C6, C8, C10 = 1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0, -2.755731922398589e-07
C12, C14, C16 = 2.08767569878681e-09, -1.1470745597729725e-11, 4.779477332387385e-14


@jit_inline
def _two_sum(a: float, b: float) -> tuple[float, float]:
    """s = fl(a + b) and the exact error e = (a + b) - s, whatever the sizes (Knuth)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


@jit_inline
def sincos_core(x: float) -> tuple[float, float]:
    """(sin x, cos x) for |x| <= LIMIT by the reduction and series of the module docstring."""
    n = np.rint(x * TWO_OVER_PI)
    r1 = x - n * PIO2_1  # exact: Sterbenz, as x and n PIO2_1 are within a factor 2 (or n = 0)
    t, e1 = _two_sum(r1, -(n * PIO2_2))
    hi, e2 = _two_sum(t, -(n * PIO2_3))
    lo = e2 + e1
    s, c = _series(hi, lo)
    q = np.int64(n) & 3
    sn = c if q & 1 else s
    cs = s if q & 1 else c
    sn = -sn if q & 2 else sn
    cs = -cs if (q + 1) & 2 else cs
    sn = x if x == 0.0 else sn  # sin(-0) = -0: the reduction's x - 0 would give +0
    return sn, cs


@jit_inline
def _series(hi: float, lo: float) -> tuple[float, float]:
    """(sin, cos) of hi + lo, |hi| <= pi/4 + a little, |lo| <= ulp(hi)."""
    z = hi * hi
    z2 = z * z
    z4 = z2 * z2
    # both series in z = hi^2 by Estrin's scheme: short dependency chains for the scalar loop
    ps = ((S3 + z * S5) + z2 * (S7 + z * S9)) + z4 * ((S11 + z * S13) + z2 * (S15 + z * S17))
    s = hi + (hi * z * ps + lo * (1.0 - 0.5 * z))
    pc = ((C4 + z * C6) + z2 * (C8 + z * C10)) + z4 * ((C12 + z * C14) + z2 * C16)
    hz = 0.5 * z
    w = 1.0 - hz
    # (1 - w) - hz is the rounding error of w (exact: 1 >= hz); hi lo the first order of lo
    c = w + (((1.0 - w) - hz) + (z2 * pc - hi * lo))
    return s, c


@jit_inline
def _scalar(x: float) -> tuple[float, float]:
    """``sincos_core`` for one argument, with its bits: where n = 0 (|2 x / pi| <= 1/2,
    which rint takes to 0) the reduction is exact and gives hi = x and lo = 0, so the series
    runs on x directly, without the reduction's latency (the plant's angles mostly)."""
    if abs(x * TWO_OVER_PI) <= 0.5:
        s, c = _series(x, 0.0)
        return x if x == 0.0 else s, c
    return sincos_core(x)


@jit_inline
def fsincos_ir(x: float) -> tuple[float, float]:
    """(sin x, cos x): ``sincos_core`` for |x| <= LIMIT, libm beyond (and for inf, nan);
    inlined at numba-IR level (the chain plant's, the module docstring)."""
    if abs(x) <= LIMIT:
        return _scalar(x)
    return np.sin(x), np.cos(x)


@jit_inline
def fsin_ir(x: float) -> float:
    """sin x with the bits of ``fsincos``, inlined at numba-IR level (as ``fsincos_ir``)."""
    if abs(x) <= LIMIT:
        return _scalar(x)[0]
    return np.sin(x)


@jit_llvm_inline
def fsincos(x: float) -> tuple[float, float]:
    """``fsincos_ir``, inlined by LLVM."""
    return fsincos_ir(x)


@jit_llvm_inline
def fsin(x: float) -> float:
    """``fsin_ir``, inlined by LLVM."""
    return fsin_ir(x)


@jit_llvm_inline
def fcos(x: float) -> float:
    """cos x with the bits of ``fsincos``."""
    if abs(x) <= LIMIT:
        return _scalar(x)[1]
    return np.cos(x)


@jit_inline
def sin_fixup(x: np.ndarray, out: np.ndarray) -> None:
    """out[b] = libm sin x[b] where |x[b]| > LIMIT (or nan): after a vectorised pass of
    ``sincos_core``, the bits of ``fsin`` for every point."""
    for b in range(np.uint64(x.shape[0])):
        if not abs(x[b]) <= LIMIT:
            out[b] = np.sin(x[b])


@jit_inline
def cos_fixup(x: np.ndarray, out: np.ndarray) -> None:
    """out[b] = libm cos x[b] where |x[b]| > LIMIT (or nan), as ``sin_fixup``."""
    for b in range(np.uint64(x.shape[0])):
        if not abs(x[b]) <= LIMIT:
            out[b] = np.cos(x[b])
