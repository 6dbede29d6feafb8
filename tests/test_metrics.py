"""Metrics on signals with closed-form integrals."""

import math

import numpy as np
import pytest

from fjm_cli.core.metrics import metrics_of_samples


def test_metrics_of_sine_error_over_two_periods():
    t = np.linspace(0.0, 2 * math.pi, 200_001)
    m = metrics_of_samples(t, np.sin(t), np.cos(t), ss_from=math.pi)
    assert m["itae"] == pytest.approx(4 * math.pi, rel=1e-8)  # int t|sin t| over [0, 2pi]
    assert m["iae"] == pytest.approx(4.0, rel=1e-8)
    assert m["ise"] == pytest.approx(math.pi, rel=1e-8)
    assert m["rmse"] == pytest.approx(math.sqrt(0.5), rel=1e-8)
    assert m["control_energy"] == pytest.approx(math.pi, rel=1e-8)
    assert m["max_abs_error"] == pytest.approx(1.0, abs=1e-9)
    assert m["max_ss_error"] == pytest.approx(1.0, abs=1e-9)
    assert m["max_abs_tau"] == pytest.approx(1.0)


def test_steady_state_window_and_exponential_error():
    t = np.linspace(0.0, 5.0, 50_001)
    e = np.exp(-t)
    m = metrics_of_samples(t, e, 2.0 * np.ones_like(t), ss_from=2.0)
    assert m["max_ss_error"] == pytest.approx(math.exp(-2.0), rel=1e-9)
    assert m["itae"] == pytest.approx(1 - 6 * math.exp(-5.0), rel=1e-7)  # int t e^-t
    assert m["control_energy"] == pytest.approx(20.0, rel=1e-12)


def test_trapezoid_is_second_order():
    errs = []
    for n in (101, 201, 401):
        t = np.linspace(0.0, 1.0, n)
        errs.append(abs(metrics_of_samples(t, t**3, t, 0.5)["ise"] - 1 / 7))
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.05)
    assert errs[1] / errs[2] == pytest.approx(4.0, rel=0.05)


def test_tau_variation_is_the_total_variation_per_second():
    """tau = a sin(w t) over n whole periods varies by 4 a per period: TV = 4 a n / T."""
    a, w, n = 0.3, 2.0, 5
    T = 2 * np.pi * n / w
    for steps in (1000, 100_000):
        t = np.linspace(0.0, T, steps + 1)
        tau = a * np.sin(w * t)
        m = metrics_of_samples(t, np.zeros_like(t), tau, 0.0)
        err = abs(m["tau_variation"] - 4 * a * n / T)
    assert err < 1e-8
    m = metrics_of_samples(t, np.zeros_like(t), np.full_like(t, 0.7), 0.0)
    assert m["tau_variation"] == 0.0
