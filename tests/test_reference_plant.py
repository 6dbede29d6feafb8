"""Reference derivatives and the plant split of eq. (2)."""

import numpy as np
import pytest

from fjm_cli.core import reference as rf
from fjm_cli.plants.single_link import E1, E2, PlantParams, alpha, plant_rhs

P = PlantParams(1.35e-3, 0.216, 0.2, 0.02, 9.8, 7.47)


@pytest.mark.parametrize(
    "ref",
    [rf.sine(0.2, 1.0), rf.sine(0.3, 2.5, 0.4, -0.1), rf.multisine([0.1, 0.05], [1, 3], [0, 1])],
)
def test_reference_derivatives_are_consistent_by_finite_differences(ref):
    h = 1e-5
    for t in np.linspace(0.0, 7.0, 9):
        r = np.array(rf.evaluate(ref, t))
        rp = np.array(rf.evaluate(ref, t + h))
        rm = np.array(rf.evaluate(ref, t - h))
        fd = (rp - rm) / (2 * h)
        np.testing.assert_allclose(r[1:], fd[:-1], atol=1e-8)


@pytest.mark.parametrize("h", [1e-4, 1e-3, 0.05])
def test_reference_at_the_rk4_stage_times_equals_direct_evaluation(h):
    """The angle-addition shortcut of reference_stages against sin/cos at each stage time."""
    ref = rf.multisine([0.2, 0.05], [1.0, 7.0], [0.0, 0.3], 0.1)
    rot = rf.half_step_rotations(ref.terms, h)
    for t in np.linspace(0.0, 30.0, 13):
        stages = rf.reference_stages(t, ref.kind, ref.terms, ref.offset, rot)
        for c, r in zip((0.0, 0.5, 1.0), stages, strict=True):
            direct = np.array(rf.evaluate(ref, t + c * h))
            # rounding, relative to the largest derivative (about 0.2 * 7^4 here)
            np.testing.assert_allclose(np.array(r), direct, rtol=0, atol=1e-14 * 0.2 * 7.0**4)


def test_sine_reference_closed_form():
    t = 0.7
    r = rf.evaluate(rf.sine(0.2, 1.5, 0.3, 0.05), t)
    assert r[0] == pytest.approx(0.2 * np.sin(1.5 * t + 0.3) + 0.05)
    assert r[4] == pytest.approx(0.2 * 1.5**4 * np.sin(1.5 * t + 0.3))


def test_plant_split_of_eq2_matches_eq1():
    rng = np.random.default_rng(1)
    for _ in range(10):
        x = rng.normal(size=4)
        tau = rng.normal()
        dx = plant_rhs(x[0], x[1], x[2], x[3], tau, P, 0.0, 0.0)
        assert dx[0] == x[1] and dx[2] == x[3]
        assert dx[1] == pytest.approx(x[2] + E1(x[0], x[2], P), rel=1e-12)
        assert dx[3] == pytest.approx(E2(x[0], x[2], P) + alpha(P) * tau, rel=1e-12)
        # eq. (1) directly
        D, J, m, l, g, k = P
        assert D * dx[1] + m * g * l * np.sin(x[0]) + k * (x[0] - x[2]) == pytest.approx(
            0, abs=1e-9
        )
        assert J * dx[3] - k * (x[0] - x[2]) == pytest.approx(tau, abs=1e-12)
