"""``coverage_1sigma`` of the evaluation report against the binomial law it follows for calibrated errors."""
from __future__ import annotations

import numpy as np
from scipy.special import ndtr
from stat_checks import check_fraction

from estimator.evaluate.metrics import coverage_1sigma

P_ONE_SIGMA = float(ndtr(1.0) - ndtr(-1.0))  # P(|e| <= sigma) for e ~ N(0, sigma^2): 0.6827


def test_calibrated_gaussian_errors_cover_one_sigma_binomially():
    """Per-axis errors drawn with the sigma the estimator reports: the 2 n axis checks are independent
    Bernoulli(0.6827) draws, so the covered count is binomial (exact interval, false-failure 1e-6);
    an estimator that reports half its real sigma covers P(|e| <= sigma / 2) = 0.383 and fails the check."""
    rng = np.random.default_rng(5)
    n = 5000
    sigma = rng.uniform(0.01, 0.5, (n, 2))
    err = sigma * rng.standard_normal((n, 2))
    covered = coverage_1sigma(err, sigma)
    check_fraction(round(covered * 2 * n), P_ONE_SIGMA, n=2 * n, p_false=1e-6)
    overconfident = coverage_1sigma(err, 0.5 * sigma)
    check_fraction(round(overconfident * 2 * n), float(ndtr(0.5) - ndtr(-0.5)), n=2 * n, p_false=1e-6)
    assert abs(overconfident - P_ONE_SIGMA) > 0.2


def test_infinite_sigma_counts_as_covered_and_no_spots_give_none():
    err = np.array([[5.0, -3.0], [0.1, 0.1]])
    sigma = np.array([[np.inf, np.inf], [0.2, 0.05]])
    assert coverage_1sigma(err, sigma) == 0.75
    assert coverage_1sigma(np.zeros((0, 2)), np.zeros((0, 2))) is None
