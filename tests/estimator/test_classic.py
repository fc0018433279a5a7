"""Properties of the classic estimators: background bias, Gaussian-fit statistics, fallbacks, frame sums."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.special import ndtr
from stat_checks import check_mean, check_sd

import estimator
from estimator import Flag
from estimator.classic import border_statistics
from estimator.gfit import gaussian_profile
from estimator.windowed import half_light_radius

CENTRE = 15.5
SIGMA = 1.6


def test_cog_background_bias_matches_closed_form(spots):
    # A flat background B per pixel adds N B at the window centre: x_cog = (F x0 + N B c) / (F + N B).
    flux, background, truth = 1e4, 5.0, np.array([13.3, 17.8])
    windows = spots(truth[0], truth[1], sigma=SIGMA, flux=flux, background=background)
    nb = 32 * 32 * background
    expected = (flux * truth + nb * CENTRE) / (flux + nb)
    np.testing.assert_allclose(estimator.get("cog")(windows)[0], expected, rtol=0, atol=1e-9)


def test_thresholds_remove_most_of_the_cog_background_bias(spots):
    # Noiseless flat background: CoG is biased by ~0.75 px (closed form above); ATCoG subtracts the exact
    # border median (bias < 1e-9 px); TCoG's 10 %-of-peak threshold lies above the background, leaving
    # only its clipping error (< 1.5e-2 px, i.e. < 2 % of the CoG bias).
    truth = np.array([13.3, 17.8])
    windows = spots(truth[0], truth[1], sigma=SIGMA, flux=1e4, background=5.0)
    bias = {name: np.hypot(*(estimator.get(name)(windows)[0] - truth)) for name in ("cog", "tcog", "atcog")}
    assert bias["cog"] > 0.7
    assert bias["atcog"] < 1e-9
    assert bias["tcog"] < 0.02 * bias["cog"]


def test_adaptive_threshold_removes_background_bias_under_noise(spots):
    # 400 noisy repeats (Poisson + read noise): the mean error of ATCoG and TCoG is a small fraction of
    # CoG's: each axis's true bias below 0.05 / sqrt(2) of CoG's (so the bias vector below 0.05 of it), the
    # sample mean allowed its Student-t bound on top (false-failure probability 1e-6).
    rng = np.random.default_rng(31)
    n, truth = 400, np.array([13.3, 17.8])
    clean = np.repeat(spots(truth[0], truth[1], sigma=SIGMA, flux=1e4, background=5.0), n, axis=0)
    windows = rng.poisson(clean) + rng.normal(0.0, 2.0, clean.shape)
    errors = {name: estimator.get(name)(windows) - truth for name in ("cog", "tcog", "atcog")}
    cog_bias = np.linalg.norm(errors["cog"].mean(axis=0))
    assert cog_bias > 0.7
    for name in ("tcog", "atcog"):
        check_mean(errors[name], 0.0, slack=0.05 * cog_bias / np.sqrt(2), p_false=1e-6)


def test_border_statistics_match_gaussian_noise():
    rng = np.random.default_rng(32)
    windows = 100.0 + rng.normal(0.0, 4.0, (200, 32, 32))
    bkg, sigma = border_statistics(windows)
    # 240 border pixels per window, 200 windows: the median of a symmetric law is unbiased; 1.4826 MAD is
    # consistent for the sd, its finite-sample bias at 240 pixels below 0.5 % (Croux & Rousseeuw 1992:
    # a factor ~ n / (n - 0.8)), allowed as slack. The means are checked against their Student-t bounds.
    check_mean(bkg, 100.0, p_false=1e-6)
    check_mean(sigma / 4.0, 1.0, slack=0.005, p_false=1e-6)


def test_cog_of_frame_corner_window_equals_full_frame_float64_sum(spots):
    # The spot near the corner of a 2048 x 2048 frame: the frame-coordinate first moment computed over the
    # whole frame in float64 and the window estimate plus its origin agree to 1e-9 px.
    window = spots(29.6, 30.3, sigma=1.2)[0]
    frame = np.zeros((2048, 2048))
    frame[2016:, 2016:] = window
    total = frame.sum()
    cols = np.arange(2048.0)
    direct = np.array([(frame.sum(axis=0) * cols).sum() / total, (frame.sum(axis=1) * cols).sum() / total])
    got = estimator.get("cog")(window[None], origins=[[2016.0, 2016.0]])[0]
    np.testing.assert_allclose(got, direct, rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", ["cog", "tcog", "atcog", "iwcog", "gfit", "windowed"])
def test_estimate_is_invariant_to_photon_scale(name, spots):
    windows = np.random.default_rng(33).poisson(spots([15.3, 14.2], [16.6, 17.1], background=3.0)) * 1.0
    small = estimator.get(name)(windows)
    np.testing.assert_allclose(estimator.get(name)(windows * 1e9), small, rtol=0, atol=1e-9)


def test_gfit_shot_noise_variance_matches_least_squares_closed_form(spots):
    # Pure shot noise, no background: unweighted least squares on a Gaussian spot has variance
    # (16/9) s_a^2 / N per axis (Mortensen et al. 2010, eq. 5 with b = 0), s_a^2 = s^2 + 1/12 px^2.
    # 500 repeats x 2 axes: the sample sd against its chi-square interval (about +-10 %) and the mean
    # against zero, each at a false-failure probability of 1e-3.
    rng = np.random.default_rng(34)
    n, photons, truth = 500, 1e4, np.array([15.37, 16.21])
    clean = np.repeat(spots(truth[0], truth[1], sigma=SIGMA, flux=photons), n, axis=0)
    result = estimator.get("gfit").estimate(rng.poisson(clean).astype(float))
    assert result.count(Flag.FALLBACK) == 0
    err = result.xy - truth
    closed = 16 / 9 * (SIGMA**2 + 1 / 12) / photons
    check_sd(err, np.sqrt(closed), p_false=1e-3)
    check_mean(err, 0.0, sd=np.sqrt(closed), p_false=1e-3)


def test_gfit_uncertainty_matches_scatter_under_white_noise(spots):
    # Background-dominated Gaussian noise (sd 10 per pixel): least squares is the ML fit, and its variance
    # is the background-limited closed form 8 pi s_a^4 b / N^2 (Thompson et al. 2002; Mortensen eq. 5 with
    # b the pixel variance). The scatter matches it within the chi-square interval of 500 repeats (about
    # +-10 % at a false-failure probability of 1e-3); the reported sigma_xy is that closed form evaluated at
    # each fit's flux, width and noise estimate, which vary by well under 1 % here: within 2 %.
    rng = np.random.default_rng(35)
    n, photons, noise, truth = 500, 2e4, 10.0, np.array([15.81, 15.12])
    clean = np.repeat(spots(truth[0], truth[1], sigma=SIGMA, flux=photons, background=50.0), n, axis=0)
    result = estimator.get("gfit").estimate(clean + rng.normal(0.0, noise, clean.shape))
    closed = np.sqrt(8 * np.pi * (SIGMA**2 + 1 / 12) ** 2 * noise**2 / photons**2)
    check_sd(result.xy - truth, closed, p_false=1e-3)
    np.testing.assert_allclose(np.median(result.sigma_xy, axis=0) / closed, 1.0, atol=0.02)


def test_gfit_fallback_is_counted_and_returns_the_start(spots):
    # Spots centred 2.5 px outside the window: the fit follows them out and falls back to its start,
    # the adaptive-threshold CoG; spots inside fit normally.
    x0 = np.array([15.2, -2.5, 16.1, -2.5, 14.8, -2.5])
    windows = spots(x0, np.full(6, 15.7), sigma=SIGMA)
    result = estimator.get("gfit").estimate(windows)
    out = x0 < 0
    assert result.count(Flag.FALLBACK) == 3
    assert ((result.flags & Flag.FALLBACK) != 0).tolist() == out.tolist()
    np.testing.assert_array_equal(result.xy[out], estimator.get("atcog")(windows[out]))
    assert np.isinf(result.sigma_xy[out]).all()
    np.testing.assert_allclose(result.xy[~out, 0], x0[~out], rtol=0, atol=1e-6)


def test_gfit_circular_and_elliptical_agree_on_a_round_spot(spots):
    windows = spots([15.3, 16.7], [14.9, 16.2], sigma=SIGMA)
    np.testing.assert_allclose(
        estimator.get("gfit", shape="circular")(windows), estimator.get("gfit")(windows), rtol=0, atol=1e-6
    )


def test_gaussian_profile_derivatives_match_finite_differences():
    c, ls, h = np.array([7.3, 0.2]), np.log(np.array([1.4, 0.7])), 1e-6
    e, de_dc, de_dls = gaussian_profile(c, ls, 16)
    # The pixels 0..15 span [-0.5, 15.5]: the flux inside is ndtr((15.5 - c) / s) - ndtr((-0.5 - c) / s),
    # ndtr(1) exactly for the second profile (its left edge one sigma from the centre). The per-pixel terms
    # telescope to that up to the rounding of 16 float64 differences (~1e-15).
    inside = ndtr((15.5 - c) / np.exp(ls)) - ndtr((-0.5 - c) / np.exp(ls))
    np.testing.assert_allclose(inside[1], ndtr(1.0), rtol=0, atol=1e-15)
    np.testing.assert_allclose(e.sum(axis=1), inside, rtol=0, atol=1e-14)
    fd_c = (gaussian_profile(c + h, ls, 16)[0] - gaussian_profile(c - h, ls, 16)[0]) / (2 * h)
    fd_ls = (gaussian_profile(c, ls + h, 16)[0] - gaussian_profile(c, ls - h, 16)[0]) / (2 * h)
    np.testing.assert_allclose(de_dc, fd_c, rtol=0, atol=1e-8)
    np.testing.assert_allclose(de_dls, fd_ls, rtol=0, atol=1e-8)


def test_half_light_radius_of_gaussian_is_sigma_sqrt_2ln2(spots):
    # The windowed centroid's window sigma 2 r50 / 2.3548 then equals the spot sigma; pixel-centre
    # distances discretise the growth curve, hence the 3 % band.
    windows = spots([15.2, 16.4], [16.3, 15.1], sigma=2.0)
    r50 = half_light_radius(windows, np.array([[15.2, 16.3], [16.4, 15.1]]))
    np.testing.assert_allclose(r50, 2.0 * np.sqrt(2 * np.log(2)), rtol=0.03)


def test_windowed_converges_to_its_step_rule_on_mismatched_widths(spots):
    # Spot widths from 1.2 to 3.5 px: the window width follows each spot, and the iteration ends within
    # its 2e-4 px step rule of the truth (noiseless), without falling back. Narrower spots are aliased by
    # the pixel-centre weights (measured: 3.8e-4 px at sigma 1.0, 1.5e-2 px at 0.8).
    truth = np.array([15.37, 16.21])
    for sigma in (1.2, 1.6, 2.5, 3.5):
        result = estimator.get("windowed").estimate(spots(truth[0], truth[1], sigma=sigma))
        assert result.flags[0] == Flag.OK, sigma
        np.testing.assert_allclose(result.xy[0], truth, rtol=0, atol=2e-4)


def test_iwcog_power_one_equals_background_subtracted_cog(spots):
    windows = np.random.default_rng(36).poisson(spots([15.3, 14.2], [16.6, 17.1], background=3.0)) * 1.0
    np.testing.assert_allclose(
        estimator.get("iwcog", power=1.0)(windows), estimator.get("atcog", k_sigma=0.0)(windows), rtol=0, atol=1e-12
    )
