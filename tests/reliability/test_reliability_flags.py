"""Honest flags of the classic estimators and the MLE: a window without signal is NO_SIGNAL at the window
centre for every one of them; the MLE flags a fitted spot mostly outside the window (TRUNCATED) and a fit
that does not describe its window (MISFIT), and leaves good fits unflagged."""
from __future__ import annotations

import numpy as np
import pytest

import estimator
from estimator import Flag

NAMES = ["cog", "tcog", "atcog", "iwcog", "windowed", "gfit", "mle"]
W = 32
CENTRE = np.array([(W - 1) / 2, (W - 1) / 2])
EMPTY = {
    "all zero": np.zeros((2, W, W)),
    "all negative": np.full((2, W, W), -5.0),
    "constant": np.full((2, W, W), 7.0),
    "constant 3e38": np.full((2, W, W), 3e38),
}


@pytest.fixture(scope="module")
def mle():
    return estimator.get("mle")


@pytest.mark.parametrize("window", list(EMPTY))
@pytest.mark.parametrize("name", NAMES)
def test_a_window_without_signal_is_no_signal_at_the_centre(name, window, mle):
    est = mle if name == "mle" else estimator.get(name)
    origins = np.array([[0.0, 0.0], [100.0, 200.0]])
    result = est.estimate(EMPTY[window], np.zeros((2, 5)), origins)
    assert np.all(result.flags & Flag.NO_SIGNAL), result.flags
    np.testing.assert_array_equal(result.xy, CENTRE + origins)
    if result.sigma_xy is not None:
        assert np.all(np.isinf(result.sigma_xy))  # no uncertainty to offer for no position


@pytest.mark.parametrize("name", ["cog", "tcog", "mle"])
def test_estimators_of_absolute_weights_flag_every_all_negative_window(name, mle):
    """A ramp of -1 to -50: no pixel holds light. (Estimators that subtract the border median measure light
    relative to it, so on such a ramp they see its upper part; they flag only what does not rise above it.)"""
    est = mle if name == "mle" else estimator.get(name)
    ramp = -np.linspace(1.0, 50.0, W * W).reshape(1, W, W)
    result = est.estimate(ramp, np.zeros((1, 5)))
    assert result.flags[0] & Flag.NO_SIGNAL
    np.testing.assert_array_equal(result.xy[0], CENTRE)


def test_mle_on_an_all_negative_spot_shaped_window_flags_no_signal(mle):
    """-1e6 e- plus a spot of 1e5 e-: every pixel negative. The fit used to return flag 0 with sigma 0.01 px."""
    spot = mle.model(np.zeros((1, 5)), np.array([[15.3, 15.8]]))
    result = mle.estimate(-1e6 + 1e5 * spot, np.zeros((1, 5)))
    assert result.flags[0] == Flag.NO_SIGNAL and np.all(np.isinf(result.sigma_xy))
    np.testing.assert_array_equal(result.xy[0], CENTRE)


def test_mle_flags_a_spot_mostly_outside_the_window_as_truncated(mle):
    rng = np.random.default_rng(3)
    truth = np.array([[-2.0, 15.5], [33.0, 12.0]])
    image = mle.model(np.zeros((2, 5)), truth)
    assert np.all(image.sum(axis=(1, 2)) < 0.3)
    windows = rng.poisson(1e5 * image + 2.0) + rng.normal(0.0, 3.0, image.shape)
    result = mle.estimate(windows, np.zeros((2, 5)))
    assert np.all(result.flags & Flag.TRUNCATED), result.flags


def test_mle_flags_a_saturated_spot_as_misfit_and_leaves_good_fits_alone(mle):
    rng = np.random.default_rng(4)
    seidel = rng.uniform(-3.0, 3.0, (6, 5))
    truth = 15.5 + rng.uniform(-3.0, 3.0, (6, 2))
    image = mle.model(seidel, truth)
    windows = rng.poisson(1e5 * image + 2.0) + rng.normal(0.0, 3.0, image.shape)
    good = mle.estimate(windows, seidel)
    assert not good.flags.any(), good.flags
    saturated = np.minimum(windows, 0.3 * windows.max(axis=(1, 2), keepdims=True))
    assert np.all(mle.estimate(saturated, seidel).flags & Flag.MISFIT)
