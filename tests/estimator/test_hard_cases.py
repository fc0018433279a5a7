"""Hard cases stay numerically stable: finite output or a documented flag, clear errors for bad input."""
from __future__ import annotations

import numpy as np
import pytest

import estimator
from estimator import Flag

NAMES = sorted(set(estimator.names()) | {"mle", "net"})
CLASSIC = ["atcog", "cog", "gfit", "iwcog", "tcog", "windowed"]
W = 32


def make(name: str) -> estimator.Estimator:
    """The estimator ``name``; one that is expected but not registered, or that cannot be built (a learned
    estimator whose shipped checkpoint is missing), fails the test: it is a broken estimator, not one to skip."""
    if name not in estimator.names():
        pytest.fail(f"estimator {name!r} is not registered (registered: {', '.join(estimator.names())})")
    try:
        return estimator.get(name)
    except FileNotFoundError as err:
        pytest.fail(f"estimator {name!r} cannot be built: a file it needs is missing: {err}")


def assert_finite_or_flagged(result) -> None:
    assert np.isfinite(result.xy).all()
    inside = (result.xy >= -0.5).all(axis=1) & (result.xy <= W - 0.5).all(axis=1)
    assert ((result.flags & Flag.OUTSIDE_WINDOW) != 0).tolist() == (~inside).tolist()


@pytest.mark.parametrize("name", NAMES)
class TestHardCases:
    @pytest.mark.parametrize("snr_db", [0.0, -6.0, -12.0])
    def test_low_snr_gives_finite_or_flagged_output(self, name, spots, snr_db):
        # Peak SNR: the brightest pixel's expected signal over the per-pixel noise sigma.
        est = make(name)
        rng = np.random.default_rng(21)
        background, read = 50.0, 3.0
        noise = np.sqrt(background + read**2)
        unit = spots(15.4, 16.3, flux=1.0)
        flux = 10 ** (snr_db / 20) * noise / unit.max()
        clean = np.repeat(spots(15.4, 16.3, flux=flux, background=background), 32, axis=0)
        windows = rng.poisson(clean) + rng.normal(0.0, read, clean.shape)
        assert_finite_or_flagged(est.estimate(windows, np.zeros((32, 5))))

    def test_no_signal_window_gives_finite_output(self, name):
        est = make(name)
        rng = np.random.default_rng(22)
        windows = rng.poisson(40.0, (16, W, W)) + rng.normal(0.0, 3.0, (16, W, W))
        assert_finite_or_flagged(est.estimate(windows, np.zeros((16, 5))))

    def test_strong_aberration_priors_accepted(self, name, spots):
        est = make(name)
        priors = np.full((2, 5), 4 * np.pi) * np.array([[1.0], [-1.0]])
        assert_finite_or_flagged(est.estimate(spots([15.2, 16.4], [16.1, 14.9]), priors))

    @pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
    def test_non_finite_prior_raises_naming_priors(self, name, spots, bad):
        est = make(name)
        priors = np.zeros((2, 5))
        priors[1, 3] = bad
        with pytest.raises(ValueError, match=r"priors: entry \[1, 3\]"):
            est(spots([15.0, 16.0], [15.0, 16.0]), priors)

    def test_prior_of_wrong_shape_raises(self, name, spots):
        with pytest.raises(ValueError, match=r"priors: shape \(2, 4\)"):
            make(name)(spots([15.0, 16.0], [15.0, 16.0]), np.zeros((2, 4)))

    def test_nan_pixel_raises_naming_windows(self, name, spots):
        windows = spots([15.0, 16.0], [15.0, 16.0])
        windows[0, 3, 4] = np.nan
        with pytest.raises(ValueError, match=r"windows: pixel \[0, 3, 4\]"):
            make(name)(windows)

    def test_non_finite_origin_raises_naming_origins(self, name, spots):
        with pytest.raises(ValueError, match="origins"):
            make(name)(spots(15.0, 15.0), origins=[[np.inf, 0.0]])


@pytest.mark.parametrize("name", CLASSIC)
def test_saturated_spot_stays_within_5e_2_px(name, spots):
    # Clipping at 30 % of the peak keeps the spot nearly symmetric; the residual asymmetry of the clipped
    # pixel grid at a sub-pixel offset costs at most ~3e-2 px (measured over a grid of offsets).
    grid = np.linspace(15.0, 16.0, 5)
    x0, y0 = np.meshgrid(grid, grid + 0.3)
    truth = np.column_stack([x0.ravel(), y0.ravel()])
    clean = spots(truth[:, 0], truth[:, 1])
    windows = np.minimum(clean, 0.3 * clean.max())
    result = estimator.get(name).estimate(windows)
    np.testing.assert_allclose(result.xy, truth, rtol=0, atol=5e-2)


@pytest.mark.parametrize("name", CLASSIC)
def test_spot_half_outside_window(name, spots):
    # Centre on the window's left edge: moment estimators see half a spot and are pulled inwards along x,
    # stay exact along y (the truncation is symmetric in y); the Gaussian fit models the truncation.
    truth = np.column_stack([np.full(4, -0.3), np.linspace(15.0, 16.0, 4)])
    result = estimator.get(name).estimate(spots(truth[:, 0], truth[:, 1]))
    assert_finite_or_flagged(result)
    y_tol = 1e-2 if name == "tcog" else 1e-6
    np.testing.assert_allclose(result.xy[:, 1], truth[:, 1], rtol=0, atol=y_tol)
    if name == "gfit":
        np.testing.assert_allclose(result.xy[:, 0], truth[:, 0], rtol=0, atol=1e-6)
    else:
        assert (result.xy[:, 0] > truth[:, 0] + 0.5).all()


def test_unflagged_mle_results_lie_within_5_sigma_on_hard_cases():
    """40 hard cases (fixed seed): Seidel coefficients uniform in +-4 pi, a quarter of the vectors at the
    corners |S_i| = 4 pi; half the spots within 3 px of a window edge or up to 3 px beyond it; 1e1 to 1e7
    photo-electrons (log-uniform) on 2 e- background and 3 e- read noise. Every result the MLE leaves
    unflagged lies within 5 of its own sigma on both axes in at least 99 % of the cases (here: all), and
    the flags do work: the results outside 5 sigma all carry one (TRUNCATED, MISFIT, NO_SIGNAL, ...)."""
    from estimator.mle import MaximumLikelihood

    mle = MaximumLikelihood()
    rng = np.random.default_rng(0)
    n, four_pi = 40, 4 * np.pi
    seidel = rng.uniform(-four_pi, four_pi, (n, 5))
    corner = rng.random(n) < 0.25
    seidel[corner] = four_pi * rng.choice([-1.0, 1.0], (int(corner.sum()), 5))
    truth = rng.uniform(3.0, 28.0, (n, 2))
    edge = np.flatnonzero(rng.random(n) < 0.5)
    axis = rng.integers(0, 2, edge.size)
    truth[edge, axis] = np.where(rng.random(edge.size) < 0.5, rng.uniform(-3.0, 2.0, edge.size),
                                 rng.uniform(29.0, 34.0, edge.size))
    flux = 10 ** rng.uniform(1.0, 7.0, n)
    image = mle.model(seidel, truth)
    windows = rng.poisson(flux[:, None, None] * image + 2.0) + rng.normal(0.0, 3.0, image.shape)
    result = mle.estimate(windows, seidel)
    within = (np.abs(result.xy - truth) <= 5 * result.sigma_xy).all(axis=1)
    unflagged = result.flags == 0
    assert unflagged.sum() >= 15, "too few unflagged cases for the test to mean anything"
    assert np.mean(within[unflagged]) >= 0.99, np.flatnonzero(unflagged & ~within)
    assert (~within & ~unflagged).any()  # hard enough: some results are off, and flagged
    assert result.count(Flag.TRUNCATED) > 0 and result.count(Flag.MISFIT) > 0
