"""fjm's sine and cosine (core.trig): accuracy against long double, symmetries, the libm
fallback beyond LIMIT, and the same bits from a vectorised pass as from the scalar calls."""

import numpy as np
import pytest
from numba import njit

from fjm_cli.core import trig


@njit(error_model="numpy")
def _scalar(x, s, c):
    for i in range(x.shape[0]):
        s[i], c[i] = trig.fsincos(x[i])


@njit(error_model="numpy")
def _apart(x, s, c):
    for i in range(x.shape[0]):
        s[i], c[i] = trig.fsin(x[i]), trig.fcos(x[i])


@njit(error_model="numpy")
def _lanes(x, s, c):  # as the batched loops call it: a vectorised pass, then the fix-ups
    for b in range(np.uint64(x.shape[0])):
        s[b], c[b] = trig.sincos_core(x[b])
    trig.sin_fixup(x, s)
    trig.cos_fixup(x, c)


def _eval(f, x):
    s, c = np.empty_like(x), np.empty_like(x)
    f(x, s, c)
    return s, c


def _ulps(got: np.ndarray, x: np.ndarray, fn) -> np.ndarray:
    """|got - fn(x)| in units of the last place of the double result, fn in long double."""
    ref = fn(x.astype(np.longdouble))
    return np.abs((got - ref) / np.spacing(np.abs(ref).astype(np.float64))).astype(float)


@pytest.mark.parametrize("hi", [np.pi / 4, 10.0, trig.LIMIT])
def test_within_one_ulp_of_long_double(hi: float) -> None:
    x = np.random.default_rng(7).uniform(-hi, hi, 400_000)
    s, c = _eval(_scalar, x)
    assert _ulps(s, x, np.sin).max() < 1.0
    assert _ulps(c, x, np.cos).max() < 1.0
    sa, ca = _eval(_apart, x)
    assert np.array_equal(sa, s) and np.array_equal(ca, c)  # fsin, fcos: the same bits
    # and it is libm's result for most arguments (glibc's sin is nearly correctly rounded)
    assert np.mean(s == np.sin(x)) > 0.9 and np.mean(c == np.cos(x)) > 0.9


def test_near_multiples_of_half_pi_keep_their_relative_accuracy() -> None:
    """The reduction's hard case: x next to n pi/2, where sin or cos is the tiny remainder."""
    n = np.arange(1, int(trig.LIMIT / (np.pi / 2)))
    base = (n.astype(np.longdouble) * (np.longdouble(np.pi) / 2)).astype(np.float64)
    x = np.concatenate([np.nextafter(base, -np.inf), base, np.nextafter(base, np.inf)])
    s, c = _eval(_scalar, x)
    assert _ulps(s, x, np.sin).max() < 1.0
    assert _ulps(c, x, np.cos).max() < 1.0


def test_symmetries_and_small_arguments_bit_for_bit() -> None:
    x = np.random.default_rng(3).uniform(0.0, trig.LIMIT, 100_000)
    s, c = _eval(_scalar, x)
    sm, cm = _eval(_scalar, -x)
    assert np.array_equal(sm, -s) and np.array_equal(cm, c)  # sin odd, cos even
    tiny = np.array([0.0, 1e-300, 5e-324, 1e-9])
    st, ct = _eval(_scalar, tiny)
    assert np.array_equal(st, [*tiny[:3].tolist(), np.sin(1e-09)]) and np.all(ct == 1.0)
    assert np.signbit(_eval(_scalar, np.array([-0.0]))[0][0])  # sin(-0) = -0


def test_beyond_the_limit_and_non_finite_is_libm() -> None:
    x = np.array([trig.LIMIT * 1.0000001, -1e6, 3e300, np.inf, -np.inf, np.nan])
    s, c = _eval(_scalar, x)
    with np.errstate(invalid="ignore"):  # sin(inf) is nan, as it should be
        np.testing.assert_array_equal(s, np.sin(x))
        np.testing.assert_array_equal(c, np.cos(x))


def test_a_vectorised_pass_gives_the_scalar_bits() -> None:
    """The batched loops' contract: the series over many points, the fix-ups, then the bits of
    the scalar fsincos, point by point, wherever the point lies."""
    rng = np.random.default_rng(11)
    x = np.concatenate(
        [rng.uniform(-20, 20, 5000), rng.uniform(-1e5, 1e5, 500), [np.nan, np.inf, 8192.0]]
    )
    rng.shuffle(x)
    np.testing.assert_array_equal(_eval(_lanes, x)[0], _eval(_scalar, x)[0])
    np.testing.assert_array_equal(_eval(_lanes, x)[1], _eval(_scalar, x)[1])


def test_pythagoras_and_the_addition_theorem() -> None:
    x = np.random.default_rng(5).uniform(-50, 50, 100_000)
    y = np.random.default_rng(6).uniform(-50, 50, 100_000)
    sx, cx = _eval(_scalar, x)
    sy, cy = _eval(_scalar, y)
    assert np.abs(sx * sx + cx * cx - 1.0).max() < 4e-16
    sxy, _ = _eval(_scalar, x + y)
    # sin(x + y) of the rounded sum against the theorem's products: a few ulp of the inputs
    assert np.abs(sxy - (sx * cy + cx * sy)).max() < 2e-14
