"""Chebyshev basis eq. (3)-(4) against numpy.polynomial, RBF against its formula, Jacobians by
finite differences."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.polynomial import chebyshev as npcheb

from fjm_cli.core import approximators as ap

states = st.lists(st.floats(-1.5, 1.5), min_size=4, max_size=4).map(np.array)


@given(x=states, order=st.integers(1, 8))
@settings(max_examples=60, deadline=None)
def test_chebyshev_basis_matches_numpy(x, order):
    net = ap.chebyshev(order)
    phi = ap.phi(net, x)
    assert phi.shape == (1 + 4 * order,)
    assert phi[0] == 1.0
    for j in range(4):
        for i in range(1, order + 1):
            coef = np.zeros(i + 1)
            coef[i] = 1.0
            assert phi[1 + j * order + i - 1] == pytest.approx(
                npcheb.chebval(x[j], coef), abs=1e-10
            )


def test_rbf_basis_matches_its_formula():
    rng = np.random.default_rng(3)
    centers = rng.normal(size=(7, 4))
    net = ap.rbf(centers, 1.5)
    x = rng.normal(size=4)
    expected = np.exp(-np.sum((x - centers) ** 2, axis=1) / (2 * 1.5**2))
    np.testing.assert_allclose(ap.phi(net, x), expected, rtol=1e-14)


@pytest.mark.parametrize("net", [ap.chebyshev(3), ap.chebyshev(6), ap.rbf(np.zeros((5, 4)), 1.5)])
def test_jacobian_matches_central_differences(net):
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = rng.uniform(-1, 1, size=4)
        J = ap.phi_jacobian(net, x)
        h = 1e-6
        for j in range(4):
            dx = np.zeros(4)
            dx[j] = h
            fd = (ap.phi(net, x + dx) - ap.phi(net, x - dx)) / (2 * h)
            np.testing.assert_allclose(J[:, j], fd, atol=1e-7)


def test_bad_networks_are_rejected():
    with pytest.raises(ValueError):
        ap.chebyshev(0)
    with pytest.raises(ValueError):
        ap.rbf(np.zeros((3, 2)), 1.0)
    with pytest.raises(ValueError):
        ap.rbf(np.zeros((3, 4)), 0.0)
