"""The frame shot-noise sampler is the Poisson distribution, drawn in a fixed order."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from simulator.render.shot import GUIDE_CELLS, MAX_TABLE_LEVEL, flat_poisson, frame_shot_noise, poisson_inverse_table


@pytest.mark.parametrize("level", [0.3, 20.0, 517.25])
def test_flat_poisson_matches_poisson_pmf(level: float) -> None:
    n = 1_000_000
    counts = flat_poisson(level, n, np.random.default_rng(11))
    assert np.all(counts == np.round(counts)) and counts.min() >= 0
    # Mean and variance within 5 standard errors (var of the sample variance ~ (2 lam^2 + lam) / n).
    assert abs(counts.mean() - level) < 5 * np.sqrt(level / n)
    assert abs(counts.var() - level) < 5 * np.sqrt((2 * level**2 + level) / n)
    # Every count with at least 50 expected occurrences: observed within 5 binomial sigmas.
    values, observed = np.unique(counts, return_counts=True)
    expected = n * stats.poisson.pmf(values, level)
    sigma = np.sqrt(expected * (1 - expected / n))
    keep = expected >= 50
    assert keep.sum() >= 3
    assert np.all(np.abs(observed[keep] - expected[keep]) < 5 * sigma[keep])
    chi2 = np.sum((observed[keep] - expected[keep]) ** 2 / expected[keep])
    assert stats.chi2.sf(chi2, keep.sum() - 1) > 1e-4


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
