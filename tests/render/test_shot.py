"""The frame shot-noise sampler is the Poisson distribution, drawn in a fixed order."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from stat_checks import check_counts, check_mean, check_variance

from simulator.render.shot import GUIDE_CELLS, MAX_TABLE_LEVEL, flat_poisson, frame_shot_noise, poisson_inverse_table


@pytest.mark.parametrize("level", [0.3, 20.0, 517.25])
def test_flat_poisson_matches_poisson_pmf(level: float) -> None:
    n = 1_000_000
    counts = flat_poisson(level, n, np.random.default_rng(11))
    assert np.all(counts == np.round(counts)) and counts.min() >= 0
    # Mean and variance of Poisson(lam): both lam, the fourth central moment lam + 3 lam^2.
    check_mean(counts, level, sd=np.sqrt(level), p_false=1e-6)
    check_variance(counts, level, level + 3 * level**2, p_false=1e-6)
    # Every count with at least 50 expected occurrences: each within its binomial bound and the whole
    # histogram by Pearson's chi-square (together at a false-failure probability of 1e-4).
    values, observed = np.unique(counts, return_counts=True)
    expected = n * stats.poisson.pmf(values, level)
    assert (expected >= 50).sum() >= 3
    check_counts(observed, expected, min_expected=50, p_false=1e-4)


def test_guide_table_agrees_with_cdf_inversion_everywhere() -> None:
    """At both ends of every guide cell (and inside it) the table gives #{j : F(j) <= u}."""
    cdf, guide = poisson_inverse_table(20.0)
    cells = np.arange(GUIDE_CELLS)
    for u in (cells / GUIDE_CELLS, np.nextafter((cells + 1) / GUIDE_CELLS, 0), (cells + 0.5) / GUIDE_CELLS):
        exact = np.searchsorted(cdf, u, side="right")
        ok = guide >= 0
        assert np.array_equal(guide[ok], exact[ok])
    assert cdf[-1] == 1.0 and np.all(np.diff(cdf) >= 0)
    assert (guide < 0).sum() < 100


def test_frame_shot_noise_draw_order_is_fixed() -> None:
    """Flat pixels from one raw word each, then the lit pixels' own Poisson draws in C order."""
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    frame = np.full((64, 48), 20.0)
    lit = np.zeros(frame.shape, dtype=bool)
    lit[10:20, 5:9] = True
    frame[lit] += np.linspace(0.0, 5000.0, lit.sum())
    counts = frame_shot_noise(frame, lit, 20.0, rng_a)
    flat = flat_poisson(20.0, frame.size, rng_b).reshape(frame.shape)
    assert np.array_equal(counts[~lit], flat[~lit])
    assert np.array_equal(counts[lit], rng_b.poisson(frame[lit]))


def test_zero_level_draws_nothing_for_flat_pixels() -> None:
    rng = np.random.default_rng(3)
    state = rng.bit_generator.state
    counts = frame_shot_noise(np.zeros((32, 32)), np.zeros((32, 32), bool), 0.0, rng)
    assert np.all(counts == 0) and rng.bit_generator.state == state


def test_level_above_table_uses_numpy_poisson_on_the_frame() -> None:
    level = 2 * MAX_TABLE_LEVEL
    frame = np.full((16, 16), level)
    counts = frame_shot_noise(frame, np.zeros(frame.shape, bool), level, np.random.default_rng(9))
    assert np.array_equal(counts, np.random.default_rng(9).poisson(frame))


def test_bad_inputs_raise() -> None:
    with pytest.raises(ValueError, match="lit mask"):
        frame_shot_noise(np.zeros((4, 4)), np.zeros((4, 5), bool), 0.0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="level_e"):
        frame_shot_noise(np.zeros((4, 4)), np.zeros((4, 4), bool), -1.0, np.random.default_rng(0))
