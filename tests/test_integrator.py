"""RK4: tableau identities and the observed order of accuracy against expm."""

import numpy as np
import pytest
from scipy.linalg import expm

from fjm_cli.core.integrator import RK4_A, RK4_B, RK4_C, order_conditions, rk4_solve, rk4_step


def test_tableau_satisfies_the_order_conditions_up_to_four():
    for name, residual in order_conditions(RK4_A, RK4_B, RK4_C).items():
        assert abs(residual) < 1e-15, name
    assert np.all(np.triu(RK4_A) == 0.0), "explicit method: A strictly lower triangular"


def test_a_perturbed_tableau_fails_the_conditions():
    b = RK4_B.copy()
    b[1], b[2] = 0.5, 1 / 6  # still sums to 1, but not fourth order
    res = order_conditions(RK4_A, b, RK4_C)
    assert abs(res["b.1 = 1"]) < 1e-15
    assert max(abs(v) for v in res.values()) > 1e-3


def test_observed_order_is_four_on_a_linear_system():
    A = np.array([[0.0, 1.0, 0.0], [-4.0, -0.3, 1.0], [0.0, -1.0, -0.5]])
    y0 = np.array([1.0, 0.0, -0.5])
    T = 2.0
    exact = expm(A * T) @ y0
    ns = np.array([20, 40, 80, 160, 320])
    errs = [np.linalg.norm(rk4_solve(lambda t, y: A @ y, (0.0, T), y0, n) - exact) for n in ns]
    slope = np.polyfit(np.log(T / ns), np.log(errs), 1)[0]
    assert slope == pytest.approx(4.0, abs=0.15)


def test_step_is_exact_for_a_cubic_in_time():
    # dy/dt = 3 t^2 + 2 t: RK4 (Simpson's rule here) integrates cubics exactly
    y = rk4_step(lambda t, y: np.array([3 * t**2 + 2 * t]), 0.5, np.array([1.0]), 0.3)
    assert y[0] == pytest.approx(1.0 + (0.8**3 + 0.8**2) - (0.5**3 + 0.5**2), abs=1e-14)
