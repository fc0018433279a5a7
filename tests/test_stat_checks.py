"""The statistics helpers of :mod:`stat_checks`: they pass samples of the stated law, fail samples of
another, and fail a true law about as often as ``p_false`` says."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats
from stat_checks import (
    check_counts,
    check_fraction,
    check_fraction_at_least,
    check_ks,
    check_mean,
    check_sd,
    check_variance,
    fraction_tolerance,
    z_bound,
)


def test_z_bound():
    assert z_bound(0.05) == pytest.approx(1.959964, abs=1e-6)
    assert z_bound(0.05, two_sided=False) == pytest.approx(1.644854, abs=1e-6)
    assert z_bound(0.1, k=2) == z_bound(0.05)
    with pytest.raises(ValueError):
        z_bound(0.0)


def test_checks_accept_their_law_and_reject_another():
    rng = np.random.default_rng(0)
    x = rng.normal(1.0, 2.0, (4000, 2))
    check_mean(x, [1.0, 1.0], sd=2.0)
    check_mean(x, 1.0)
    check_sd(x, 2.0)
    check_sd(x, 2.0, mean=1.0)
    check_variance(x, 4.0, 3 * 2.0 ** 4)
    check_ks(x[:, 0], stats.norm(1.0, 2.0).cdf)
    with pytest.raises(AssertionError):
        check_mean(x, 1.3, sd=2.0)
    with pytest.raises(AssertionError):
        check_sd(x, 2.2)
    with pytest.raises(AssertionError):
        check_variance(x, 4.8, 3 * 4.8 ** 2)
    with pytest.raises(AssertionError):
        check_ks(x[:, 0], stats.norm(1.0, 3.0).cdf)
    check_mean(x, 1.3, sd=2.0, slack=0.3)  # the slack is added to the statistical bound
    check_sd(x, 2.2, rel_slack=0.1)
    inside = np.abs(rng.normal(size=20_000)) <= 1.0
    check_fraction(inside, math.erf(1 / math.sqrt(2)))
    check_fraction_at_least(inside, 0.68)
    with pytest.raises(AssertionError):
        check_fraction(inside, 0.66)
    with pytest.raises(AssertionError):
        check_fraction_at_least(inside, 0.71)
    assert fraction_tolerance(0.5, 10_000, 0.05) == pytest.approx(1.959964 * 0.005, rel=1e-6)
    counts = rng.poisson(3.0, 50_000)
    values, observed = np.unique(counts, return_counts=True)
    check_counts(observed, 50_000 * stats.poisson.pmf(values, 3.0))
    with pytest.raises(AssertionError):
        check_counts(observed, 50_000 * stats.poisson.pmf(values, 3.1))


def _fails(check, *args, **kwargs) -> bool:
    try:
        check(*args, **kwargs)
    except AssertionError:
        return True
    return False


@pytest.mark.parametrize("which", ["mean", "sd", "fraction"])
def test_false_failure_rate_is_about_p_false(which):
    """400 samples of the true law checked at p_false = 0.2 fail at most 0.2 of the time and, for the
    continuous checks, about that often (the count of failures bounded at 1e-6 either way)."""
    rng = np.random.default_rng(1)
    failures = 0
    for _ in range(400):
        if which == "mean":
            failures += _fails(check_mean, rng.normal(size=50), 0.0, sd=1.0, p_false=0.2)
        elif which == "sd":
            failures += _fails(check_sd, rng.normal(size=50), 1.0, p_false=0.2)
        else:
            failures += _fails(check_fraction, rng.random(200) < 0.3, 0.3, p_false=0.2)
    assert failures <= stats.binom.isf(1e-6, 400, 0.2)
    if which != "fraction":  # the binomial interval is conservative: its real level lies below p_false
        assert failures >= stats.binom.ppf(1e-6, 400, 0.2)
