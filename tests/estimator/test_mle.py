"""The maximum-likelihood fit of the forward model: exactness, efficiency (it reaches the bound), flags
and hard cases, and the evaluation against the bound on a small generated data set."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from stat_checks import check_mean, check_sd

from estimator import Flag
from estimator.bound import crlb
from estimator.mle import MaximumLikelihood

FOUR_PI = 4 * math.pi


@pytest.fixture(scope="module")
def mle():
    """The data set's optics and numerics (p = 1.5, w0/R = 0.4, window 32, float32 Dr.Jit, N = 96)."""
    return MaximumLikelihood()


@pytest.fixture(scope="module")
def small_mle():
    """A 16 px window and 48 pupil samples: the same physics, ~4x cheaper, for the many-repeat tests."""
    from simulator.optics import Numerics

    return MaximumLikelihood(window=16, numerics=Numerics(pupil_samples=48))


def noisy(expected: np.ndarray, rng: np.random.Generator, read_noise_e: float = 3.0) -> np.ndarray:
    return rng.poisson(expected) + rng.normal(0.0, read_noise_e, expected.shape)


def test_mle_recovers_noiseless_aberrated_spots_exactly(mle):
    """Noiseless windows of the model itself: the fit returns the truth to < 1e-4 px (measured ~2e-6,
    the float32 evaluation of the model), flux and background to 1e-5 relative."""
    rng = np.random.default_rng(1)
    b = 8
    seidel = rng.uniform(-FOUR_PI, FOUR_PI, (b, 5))
    truth = 15.5 + rng.uniform(-5.0, 5.0, (b, 2))
    flux = rng.uniform(500.0, 2e4, b)
    clean = flux[:, None, None] * mle.model(seidel, truth) + 2.0
    result = mle.estimate(clean, seidel)
    np.testing.assert_allclose(result.xy, truth, rtol=0, atol=1e-4)
    assert not result.flags.any()
    # Converged tighter than the default (ltol 1e-4 leaves the flux 1.4e-2 of its bound away, ~3e-5 here).
    fit = dataclasses.replace(mle, ltol=1e-9).fit(clean, seidel)
    np.testing.assert_allclose(fit.theta[:, 2], flux, rtol=1e-5)
    np.testing.assert_allclose(fit.theta[:, 3], 2.0, atol=1e-4)


def test_mle_uncertainty_is_the_bound_at_the_solution(mle):
    """``sigma_xy`` is the inverse Fisher at the fitted point: on a noiseless spot, the CRLB at the truth."""
    seidel = np.array([[1.0, -2.0, 1.5, 0.5, 0.8]])
    truth = np.array([[14.3, 16.6]])
    clean = 3e3 * mle.model(seidel, truth) + 2.0
    result = mle.estimate(clean, seidel)
    bound = crlb(seidel, truth, 3e3, 2.0, 3.0, model=mle.model)
    np.testing.assert_allclose(result.sigma_xy[0], [bound.sigma_x[0], bound.sigma_y[0]], rtol=1e-4)


def test_mle_on_noisy_repeats_is_unbiased_and_reaches_the_crlb(small_mle):
    """1000 noisy repeats of one aberrated spot (~20 dB): the mean error zero within its normal bound
    (standard error sigma / sqrt(n), false-failure probability 1e-4: ~4 standard errors) and the empirical
    standard deviation per axis the bound within its chi-square interval (1e-3: about +-7.4 %; its standard
    error is 2.2 %).

    The shifted-Poisson score has exactly the covariance of its Fisher matrix, so the fit's asymptotic
    variance is the bound itself; 5000 e- keeps the fit in the asymptotic regime.
    """
    rng = np.random.default_rng(2024)
    n = 1000
    seidel = np.array([0.8, 1.5, -1.0, 0.5, 0.6])
    truth = np.array([7.3, 7.8])
    image = small_mle.model(seidel[None], truth[None])[0]
    windows = noisy(np.broadcast_to(5e3 * image + 2.0, (n, 16, 16)), rng)
    result = small_mle.estimate(windows, np.tile(seidel, (n, 1)))
    assert not (result.flags & int(Flag.FALLBACK | Flag.NOT_CONVERGED)).any()
    bound = crlb(seidel[None], truth[None], 5e3, 2.0, 3.0, model=small_mle.model)
    err = result.xy - truth
    sigma = np.array([bound.sigma_x[0], bound.sigma_y[0]])
    check_mean(err, 0.0, sd=sigma, p_false=1e-4)
    check_sd(err, sigma, p_false=1e-3)


def test_mle_flags_every_all_background_window(mle):
    """No spot, background 2 e- and read noise 3 e-: the fitted flux is below 4 sigma_flux (measured
    maximum 3.98 over 200 windows), so every window carries a flag (NO_SIGNAL, or a failed fit)."""
    rng = np.random.default_rng(5)
    windows = noisy(np.full((12, 32, 32), 2.0), rng)
    result = mle.estimate(windows)
    assert np.all(result.flags != 0)
    assert np.all(np.isfinite(result.xy))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_mle_non_finite_prior_raises_naming_priors(mle, bad):
    priors = np.zeros((2, 5))
    priors[1, 3] = bad
    with pytest.raises(ValueError, match="priors"):
        mle(np.ones((2, 32, 32)), priors)


def test_mle_prior_beyond_the_pupil_sampling_raises_naming_priors(mle):
    with pytest.raises(ValueError, match="priors"):
        mle(np.ones((1, 32, 32)), np.full((1, 5), 40.0))


def test_mle_window_of_another_size_raises(mle):
    with pytest.raises(ValueError, match="windows"):
        mle(np.ones((1, 16, 16)))


def test_mle_hard_cases_give_finite_results(mle):
    """|S_i| = 4 pi on every term (two sign patterns), 0 dB, a saturated spot, a spot half outside the
    window, 1e9 photo-electrons: finite positions; all but the saturated one (a model mismatch) within
    5 bounds (or 0.05 px) of the truth."""
    from simulator.detector.snr import peak_fraction_of, photons_for_snr

    rng = np.random.default_rng(7)
    seidel = np.array([[FOUR_PI] * 5, [-FOUR_PI, FOUR_PI, -FOUR_PI, FOUR_PI, -FOUR_PI], np.zeros(5),
                       np.zeros(5), np.zeros(5), np.array([1.0, -2.0, 0.5, 1.5, -1.0])])
    truth = np.array([[15.5, 15.5], [14.0, 17.0], [15.2, 15.7], [15.6, 15.1], [0.0, 15.3], [16.2, 14.9]])
    image = mle.model(seidel, truth)
    flux = np.array([2e4, 2e4, photons_for_snr(0.0, peak_fraction_of(image[2]), 2.0, 3.0), 1e6, 5e3, 1e9])
    windows = noisy(flux[:, None, None] * image + 2.0, rng)
    windows[3] = np.minimum(windows[3], 3e4)  # full well at ~30 % of the peak
    result = mle.estimate(windows, seidel)
    good = [0, 1, 2, 4, 5]
    assert np.all(np.isfinite(result.xy)) and np.all(np.isfinite(result.sigma_xy[good]))
    bound = crlb(seidel, truth, flux, 2.0, 3.0, model=mle.model)
    err = np.linalg.norm(result.xy - truth, axis=1)
    assert np.all(err[good] < np.maximum(5 * bound.sigma_r[good], 0.05))
    assert err[3] < 0.5


def test_mle_batch_of_one_equals_batch_of_many(mle):
    # Within the fit's step tolerance: the spot model is float32, and BLAS may round a spot's rows in the
    # batch's product differently from its own (AVX2 CPUs, ~3e-8 px here; tests/estimator/test_contract.py).
    rng = np.random.default_rng(11)
    seidel = rng.uniform(-3.0, 3.0, (5, 5))
    truth = 15.5 + rng.uniform(-3.0, 3.0, (5, 2))
    windows = noisy(2e3 * mle.model(seidel, truth) + 2.0, rng)
    origins = rng.uniform(0.0, 2000.0, (5, 2))
    many = mle.estimate(windows, seidel, origins)
    for k in (0, 3):
        one = mle.estimate(windows[k:k + 1], seidel[k:k + 1], origins[k:k + 1])
        np.testing.assert_allclose(one.xy[0], many.xy[k], rtol=0, atol=mle.xtol_px)
        assert one.flags[0] == many.flags[k]


def test_mle_gain_converts_adu_to_electrons(mle):
    """Windows in ADU at gain g fit like the same windows in e- at gain 1."""
    rng = np.random.default_rng(3)
    seidel = np.array([[0.5, 1.0, -0.5, 0.2, 0.3]])
    windows = noisy(4e3 * mle.model(seidel, [[15.2, 16.1]]) + 2.0, rng)
    in_adu = MaximumLikelihood(gain_e_per_adu=2.5)
    np.testing.assert_allclose(in_adu(windows / 2.5, seidel), mle(windows, seidel), rtol=0, atol=1e-7)


def test_evaluation_against_the_bound_on_a_generated_split(tmp_path):
    """Quick mode of the benchmark on a generated data set (the data set's own optics and noise): with
    the exact prior every fit converges and the per-spot normalised error ``rms_z`` is 1 within 3
    standard errors (``sqrt(1 / (2 * 60))`` = 0.09 at most); the zero prior, which ignores tilt and
    coma, is far worse. (The RMSE ratio itself is dominated by the few spots of largest bound: with 60
    spots this seed's is 0.68, a 2.3-sigma low draw of its 14 faintest spots.)"""
    from estimator.bound_eval import evaluate_mle_vs_crlb, format_markdown, write_report
    from simulator.dataset import DatasetConfig, generate

    generate(DatasetConfig(n=400, seed=3, shard_size=400), tmp_path / "ds", progress=False)
    report = evaluate_mle_vs_crlb(tmp_path / "ds", "test", n_max=60, gammas=(0.1,),
                                  rng=np.random.default_rng(0), estimator_options={"max_iter": 15})
    exact, zero = report["conditions"]["exact"]["overall"], report["conditions"]["zero"]["overall"]
    assert exact["n"] == 60 and exact["converged_fraction"] == 1.0
    assert abs(exact["rms_z"] - 1.0) < 3 * math.sqrt(1 / (2 * 60))
    assert zero["rmse_px"] > 3 * exact["rmse_px"]
    assert sum(row["n"] for row in report["conditions"]["exact"]["by_snr_bin"]) == 60
    js, md = write_report(report, tmp_path / "out" / "mle-vs-crlb")
    assert js.exists() and "## Prior: gamma=0.1" in md.read_text() == format_markdown(report)


def test_perturb_priors_has_relative_std_gamma():
    """S (1 + gamma eps): the relative change is normal with mean 0 and sd gamma (n = 1e5; false-failure
    probability 1e-4 for each check)."""
    from estimator.bound_eval import perturb_priors

    seidel = np.full((20_000, 5), 2.0)
    rel = perturb_priors(seidel, 0.1, np.random.default_rng(9)) / seidel - 1.0
    check_mean(rel.reshape(-1), 0.0, sd=0.1, p_false=1e-4)
    check_sd(rel.reshape(-1), 0.1, mean=0.0, p_false=1e-4)


def test_from_dataset_config_uses_the_manifest_optics_and_noise():
    from simulator.dataset import DatasetConfig
    from simulator.optics import Numerics

    config = DatasetConfig(n=10, read_noise_e=5.0, w0_over_r=0.5, numerics=Numerics(pupil_samples=80)).to_dict()
    est = MaximumLikelihood.from_dataset_config(config)
    assert (est.read_noise_e, est.w0_over_r, est.model.numerics.pupil_samples) == (5.0, 0.5, 80)
    assert est.model.numerics.subpixel == Numerics().subpixel


def test_mle_with_auto_pupil_samples_picks_the_grid_its_prior_needs():
    """p = 2, w0/R = 0.5 at the corner of the paper's range (|S_i| = 4 pi): the explicit N = 96 aliases
    1.4e-4 of the energy, above the fit's 1e-4, and raises naming ``priors``; "auto" moves to 128 (6.1e-6)
    and recovers a noiseless spot of that grid to 1e-4 px."""
    from simulator.optics import Numerics, SpotModel

    seidel = np.full((1, 5), FOUR_PI)
    optics = dict(pixels_per_lambda_f_over_d=2.0, w0_over_r=0.5)
    with pytest.raises(ValueError, match="priors"):
        MaximumLikelihood(**optics)(np.ones((1, 32, 32)), seidel)
    # Converged tighter than the default ltol (1e-4 stops 1.2e-4 px, 6e-3 of the bound, short of it here).
    auto = MaximumLikelihood(**optics, numerics=Numerics(pupil_samples="auto"), ltol=1e-9)
    truth = np.array([[15.3, 16.2]])
    render = SpotModel(2.0, 0.5, numerics=Numerics(pupil_samples=128, alias_tolerance=1e-4))
    clean = 5e3 * render(seidel, truth) + 2.0
    result = auto.estimate(clean, seidel)
    assert auto.model.pupil_samples == 128 and "'auto' -> 128" in repr(auto.model)
    np.testing.assert_allclose(result.xy, truth, rtol=0, atol=1e-4)


def test_every_start_point_reaches_the_same_fit(mle):
    """The start only decides where the likelihood ascent begins: from each start point (``START_POINTS``,
    the network's included, at a random azimuth) the fits of well-exposed noisy spots agree to far below
    their sigma."""
    from estimator.mle import START_POINTS

    rng = np.random.default_rng(21)
    seidel = rng.uniform(-2.0, 2.0, (4, 5))
    phi = rng.uniform(-math.pi, math.pi, 4)
    truth = 15.5 + rng.uniform(-2.0, 2.0, (4, 2))
    windows = noisy(5e3 * mle.model(seidel, truth, azimuth_rad=phi) + 5.0, rng)
    reference = mle.estimate(windows, seidel, azimuth_rad=phi)
    assert not reference.flags.any()
    for start in START_POINTS:
        fit = dataclasses.replace(mle, start=start, ltol=1e-9).fit(windows, seidel, azimuth_rad=phi)
        assert np.linalg.norm(fit.start[:, :2] - truth, axis=1).max() < 1.5, start
        np.testing.assert_allclose(fit.theta[:, :2], reference.xy, atol=0.05 * reference.sigma_xy.min(),
                                   err_msg=start)


def test_net_start_needs_the_network_s_window():
    from simulator import validate

    with pytest.raises(validate.UsageError, match="start = 'net'.*32 x 32"):
        MaximumLikelihood(window=16, start="net")
