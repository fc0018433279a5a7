"""Checks that compare a random sample with the distribution it should follow.

Each check takes ``p_false``: the probability that it fails although the sample does follow the stated
distribution (a false failure).  The bound a check applies follows from that probability and the sample
size, not from a hand-picked tolerance; a check of several components (the columns of a ``(n, k)`` sample)
splits ``p_false`` evenly between them (Bonferroni), so ``p_false`` bounds the whole check.  The tests
draw their samples from fixed seeds, so a test that passes once passes every time; ``p_false`` says how
unlikely a failure would be with another seed, and so how much a pass proves.

``slack`` (where offered) widens a bound by a known systematic allowance (e.g. the finite-sample bias of an
estimator), kept apart from the statistical part so that each can be stated.

The helpers raise ``AssertionError`` with the numbers that failed.
"""
from __future__ import annotations

import math

import numpy as np
from scipy import stats

__all__ = ["P_FALSE", "z_bound", "check_mean", "check_sd", "check_variance", "check_fraction",
           "check_fraction_at_least", "check_counts", "check_ks", "fraction_tolerance"]

P_FALSE = 1e-6
"""Default false-failure probability of one check."""


def z_bound(p_false: float = P_FALSE, k: int = 1, two_sided: bool = True) -> float:
    """The standard normal quantile exceeded with probability ``p_false / k`` (on either side when
    ``two_sided``): e.g. 4.89 for ``p_false = 1e-6``, two-sided."""
    if not 0.0 < p_false < 1.0:
        raise ValueError(f"p_false={p_false} must lie in (0, 1)")
    return float(stats.norm.isf(p_false / k / (2.0 if two_sided else 1.0)))


def _columns(sample) -> np.ndarray:
    x = np.asarray(sample, dtype=np.float64)
    return x.reshape(x.shape[0], -1) if x.ndim > 1 else x.reshape(-1, 1)


def check_mean(sample, expected, *, sd=None, p_false: float = P_FALSE, slack=0.0) -> None:
    """The mean of ``sample`` (per column of a 2-D sample) is ``expected``: ``|mean - expected| <= slack +
    z se``, with ``se = sd / sqrt(n)`` from the known standard deviation ``sd`` (normal bound) or, without
    it, from the sample's (Student t bound with ``n - 1`` degrees of freedom)."""
    x = _columns(sample)
    n, k = x.shape
    mean = x.mean(axis=0)
    if sd is None:
        se = x.std(axis=0, ddof=1) / math.sqrt(n)
        bound = float(stats.t.isf(p_false / k / 2.0, n - 1))
    else:
        se = np.broadcast_to(np.asarray(sd, dtype=np.float64).reshape(-1), (k,)) / math.sqrt(n)
        bound = z_bound(p_false, k)
    expected = np.broadcast_to(np.asarray(expected, dtype=np.float64).reshape(-1), (k,))
    slack = np.broadcast_to(np.asarray(slack, dtype=np.float64).reshape(-1), (k,))
    off = np.abs(mean - expected)
    limit = slack + bound * se
    assert np.all(off <= limit), (f"mean {mean} differs from {expected} by {off} > {limit} "
                                  f"(n={n}, se={se}, p_false={p_false}, slack={slack})")


def check_sd(sample, expected_sd, *, p_false: float = P_FALSE, rel_slack: float = 0.0, mean=None) -> None:
    """The standard deviation of normal ``sample`` (per column) is ``expected_sd``.

    ``(n - 1) s^2 / sd^2`` follows chi-square with ``n - 1`` degrees of freedom (``n`` and the sum of
    squares about ``mean`` when the mean is known); the ratio ``s / sd`` must lie in the two-sided
    interval of that law, widened by the factors ``1 -+ rel_slack``.
    """
    x = _columns(sample)
    n, k = x.shape
    if mean is None:
        dof, ss = n - 1, ((x - x.mean(axis=0)) ** 2).sum(axis=0)
    else:
        dof, ss = n, ((x - np.asarray(mean, dtype=np.float64).reshape(1, -1)) ** 2).sum(axis=0)
    sd = np.broadcast_to(np.asarray(expected_sd, dtype=np.float64).reshape(-1), (k,))
    ratio = np.sqrt(ss / dof) / sd
    lo = math.sqrt(stats.chi2.ppf(p_false / k / 2.0, dof) / dof) * (1.0 - rel_slack)
    hi = math.sqrt(stats.chi2.isf(p_false / k / 2.0, dof) / dof) * (1.0 + rel_slack)
    assert np.all((ratio >= lo) & (ratio <= hi)), (
        f"sd / expected = {ratio} outside [{lo:.4f}, {hi:.4f}] (n={n}, p_false={p_false}, rel_slack={rel_slack})")


def check_variance(sample, expected_var, fourth_moment, *, p_false: float = P_FALSE) -> None:
    """The variance of a large ``sample`` of any law (per column) is ``expected_var``, given the law's
    fourth central moment ``mu4``: the sample variance is asymptotically normal with variance
    ``(mu4 - var^2) / n`` (e.g. ``mu4 = lam + 3 lam^2`` for Poisson(lam), ``3 sd^4`` for a normal law)."""
    x = _columns(sample)
    n, k = x.shape
    var = np.broadcast_to(np.asarray(expected_var, dtype=np.float64).reshape(-1), (k,))
    mu4 = np.broadcast_to(np.asarray(fourth_moment, dtype=np.float64).reshape(-1), (k,))
    se = np.sqrt((mu4 - var ** 2) / n)
    got = x.var(axis=0, ddof=1)
    limit = z_bound(p_false, k) * se
    assert np.all(np.abs(got - var) <= limit), (
        f"variance {got} differs from {var} by {np.abs(got - var)} > {limit} (n={n}, p_false={p_false})")


def _hits(hits, n: int | None) -> tuple[int, int]:
    if n is None:
        flags = np.asarray(hits, dtype=bool).reshape(-1)
        return int(flags.sum()), int(flags.size)
    return int(hits), int(n)


def check_fraction(hits, p: float, *, n: int | None = None, p_false: float = P_FALSE) -> None:
    """``hits`` (a boolean array, or a count out of ``n``) follows Binomial(n, p): the count lies inside
    the exact two-sided binomial interval that holds it with probability at least ``1 - p_false``."""
    k, n = _hits(hits, n)
    lo = stats.binom.ppf(p_false / 2.0, n, p)
    hi = stats.binom.isf(p_false / 2.0, n, p)
    assert lo <= k <= hi, (f"{k} of {n} ({k / n:.4f}) outside [{lo:.0f}, {hi:.0f}] for Binomial(n, p={p}) "
                           f"(p_false={p_false})")


def check_fraction_at_least(hits, p: float, *, n: int | None = None, p_false: float = P_FALSE) -> None:
    """One-sided :func:`check_fraction`: the success probability is at least ``p`` (a count below the
    ``p_false`` quantile of Binomial(n, p) fails)."""
    k, n = _hits(hits, n)
    lo = stats.binom.ppf(p_false, n, p)
    assert k >= lo, f"{k} of {n} ({k / n:.4f}) below {lo:.0f}: success probability under {p} (p_false={p_false})"


def fraction_tolerance(p: float, n: int, p_false: float = P_FALSE) -> float:
    """Absolute tolerance on a fraction estimated from ``n`` Bernoulli(p) draws: ``z sqrt(p (1 - p) / n)``
    (normal approximation of the binomial; for an exact check use :func:`check_fraction`)."""
    return z_bound(p_false) * math.sqrt(p * (1.0 - p) / n)


def check_counts(observed, expected, *, p_false: float = P_FALSE, ddof: int = 0, min_expected: float = 5.0) -> None:
    """Pearson's chi-square goodness of fit of ``observed`` counts against ``expected`` ones (cells with
    fewer than ``min_expected`` expected counts dropped; ``ddof`` parameters fitted from the data), and each
    kept cell within its own binomial bound; ``p_false`` is shared by the two tests."""
    observed = np.asarray(observed, dtype=np.float64)
    expected = np.asarray(expected, dtype=np.float64)
    keep = expected >= min_expected
    cells = int(keep.sum())
    assert cells >= 2, f"only {cells} cells with >= {min_expected} expected counts"
    total = observed.sum()
    o, e = observed[keep], expected[keep]
    sigma = np.sqrt(e * (1.0 - e / total))
    limit = z_bound(p_false / 2.0, cells) * sigma
    worst = int(np.argmax(np.abs(o - e) / limit))
    assert np.all(np.abs(o - e) <= limit), f"cell {worst}: {o[worst]:.0f} observed, {e[worst]:.1f} expected"
    chi2 = float(((o - e) ** 2 / e).sum())
    dof = cells - 1 - ddof
    p_value = float(stats.chi2.sf(chi2, dof))
    assert p_value >= p_false / 2.0, f"chi-square {chi2:.1f} on {dof} dof: p = {p_value:.2e} < {p_false / 2.0:.1e}"


def check_ks(sample, cdf, *, p_false: float = P_FALSE) -> None:
    """Kolmogorov-Smirnov test of ``sample`` against the continuous ``cdf`` (a callable or a
    ``scipy.stats`` frozen law's ``cdf``): its p-value is at least ``p_false``."""
    result = stats.kstest(np.asarray(sample, dtype=np.float64).reshape(-1), cdf)
    assert result.pvalue >= p_false, f"KS statistic {result.statistic:.4g}: p = {result.pvalue:.2e} < {p_false:.1e}"
