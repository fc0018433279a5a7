"""Detector noise and the SNR definition: moments against closed forms, determinism, saturation, errors.

Statistical tolerances follow from the sample size n. The sample variance of n draws has relative
standard deviation sqrt(2 / (n - 1) + kappa4 / (n var^2)), where kappa4 is the fourth cumulant (lambda
for Poisson, 0 for Gaussian); the sample mean has standard deviation sqrt(var / n). Each check allows
Z = 5 standard deviations, so a correct model fails a given check with probability below 1e-6 (the seeds
are fixed, so the outcome is reproducible).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import erf

from simulator.detector import (
    Adc,
    Background,
    DetectorNoise,
    FullWell,
    Gain,
    ReadNoise,
    ShotNoise,
    clip_full_well,
    electrons_to_adu,
    expected_electrons,
    peak_fraction_of,
    peak_snr,
    photons_for_snr,
    poisson_gaussian_mean,
    poisson_gaussian_variance,
    quantise_adc,
    read_noise,
    shot_noise,
    snr_db_of,
    total_snr_db_of,
)

Z = 5.0


def _var_rel_sd(n: int, lam: np.ndarray, read_e: float) -> np.ndarray:
    """Relative standard deviation of the sample variance of n Poisson(lam) + N(0, read_e^2) draws."""
    var = lam + read_e**2
    return np.sqrt(2.0 / (n - 1) + lam / (n * var**2))


def _assert_moments(samples: np.ndarray, mean: np.ndarray, var: np.ndarray, lam: np.ndarray, read_e: float):
    """Check sample mean and variance along axis 0 against the closed forms within Z standard deviations."""
    n = samples.shape[0]
    rel = np.abs(samples.var(axis=0, ddof=1) / var - 1.0)
    assert np.all(rel < Z * _var_rel_sd(n, lam, read_e)), (rel, Z * _var_rel_sd(n, lam, read_e))
    dev = np.abs(samples.mean(axis=0) - mean)
    assert np.all(dev < Z * np.sqrt(var / n)), (dev, Z * np.sqrt(var / n))


LEVELS_E = np.array([0.5, 3.0, 20.0, 400.0, 1.0e4])
N_REPEATS = 20_000


def test_shot_noise_variance_and_mean_equal_lambda():
    noise = DetectorNoise(shot=ShotNoise())
    samples = noise(np.broadcast_to(LEVELS_E, (N_REPEATS, LEVELS_E.size)), np.random.default_rng(1))
    _assert_moments(samples, LEVELS_E, LEVELS_E, LEVELS_E, 0.0)
    assert np.all(samples == np.rint(samples)), "Poisson counts must be integers"
    assert np.all(noise(np.zeros((100, 7)), np.random.default_rng(1)) == 0.0), "Poisson(0) is exactly 0"


def test_read_noise_variance_matches_sigma2():
    sigma_e = 3.0
    levels = np.array([0.0, 7.0, 1000.0])
    noise = DetectorNoise(read=ReadNoise(sigma_e))
    samples = noise(np.broadcast_to(levels, (N_REPEATS, levels.size)), np.random.default_rng(2))
    _assert_moments(samples, levels, np.full(3, sigma_e**2), np.zeros(3), sigma_e)
    np.testing.assert_array_equal(noise.variance(levels), sigma_e**2)


def test_shot_read_gain_offset_match_closed_form():
    sigma_e, gain, offset = 3.0, 2.5, 100.0
    noise = DetectorNoise(shot=ShotNoise(), read=ReadNoise(sigma_e), gain=Gain(gain, offset))
    samples = noise(np.broadcast_to(LEVELS_E, (N_REPEATS, LEVELS_E.size)), np.random.default_rng(3))
    mean, var = noise.moments(LEVELS_E)
    np.testing.assert_allclose(var, (LEVELS_E + sigma_e**2) / gain**2, rtol=1e-15)
    np.testing.assert_allclose(var, poisson_gaussian_variance(LEVELS_E, sigma_e, gain), rtol=1e-15)
    np.testing.assert_allclose(mean, poisson_gaussian_mean(LEVELS_E, gain, offset), rtol=1e-15)
    np.testing.assert_allclose(mean, LEVELS_E / gain + offset, rtol=1e-15)
    _assert_moments(samples, mean, var, LEVELS_E, sigma_e)
    assert noise.unit == "ADU" and DetectorNoise(shot=ShotNoise()).unit == "e-"


def test_full_frame_with_background_matches_closed_form():
    """A 2048 x 2048 frame, pooled over its 4.2 million pixels, with a background stage."""
    level_e, background_e, sigma_e, gain = 40.0, 2.0, 3.0, 1.5
    noise = DetectorNoise(
        background=Background(background_e), shot=ShotNoise(), read=ReadNoise(sigma_e), gain=Gain(gain)
    )
    frame = noise(np.full((2048, 2048), level_e), np.random.default_rng(4), dtype=np.float32)
    assert frame.dtype == np.float32 and frame.shape == (2048, 2048)
    lam = level_e + background_e
    mean, var = noise.moments(level_e)
    assert mean == pytest.approx(lam / gain, rel=1e-15) and var == pytest.approx((lam + sigma_e**2) / gain**2)
    pixels = frame.astype(np.float64).reshape(-1, 1)
    _assert_moments(pixels, np.array([mean]), np.array([var]), np.array([lam]), sigma_e)


def test_per_image_read_noise_broadcasts_over_a_window_batch():
    sigma_e = np.array([0.0, 1.0, 4.0])[:, None, None]
    charge = np.full((3, 64, 64), 10.0)
    out = read_noise(charge, sigma_e, np.random.default_rng(5))
    np.testing.assert_array_equal(out[0], 10.0)
    n = 64 * 64
    for k in (1, 2):
        rel = abs(out[k].var(ddof=1) / sigma_e[k, 0, 0] ** 2 - 1.0)
        assert rel < Z * math.sqrt(2.0 / (n - 1))


def test_expected_electrons_scales_each_image_and_adds_its_background():
    image = np.random.default_rng(6).random((4, 8, 8))
    signal = np.array([1.0, 10.0, 100.0, 0.0])
    background = np.array([0.0, 2.0, 0.5, 3.0])
    out = expected_electrons(image, signal, background)
    for k in range(4):
        np.testing.assert_array_equal(out[k], image[k] * signal[k] + background[k])
    np.testing.assert_array_equal(expected_electrons(image[0], 5.0, 1.0), image[0] * 5.0 + 1.0)


def test_same_seed_same_bytes_different_seed_different():
    noise = DetectorNoise(shot=ShotNoise(), read=ReadNoise(3.0), gain=Gain(2.0, 10.0), adc=Adc(12))
    expected = np.random.default_rng(7).random((5, 32, 32)) * 100.0
    a = noise(expected, np.random.default_rng(123))
    b = noise(expected, np.random.default_rng(123))
    c = noise(expected, np.random.default_rng(124))
    assert a.tobytes() == b.tobytes()
    assert np.mean(a != c) > 0.5


def test_float32_output_is_the_cast_of_float64():
    noise = DetectorNoise(shot=ShotNoise(), read=ReadNoise(3.0))
    expected = np.random.default_rng(8).random((4, 32, 32)) * 1000.0
    out64 = noise(expected, np.random.default_rng(9))
    out32 = noise(expected, np.random.default_rng(9), dtype=np.float32)
    assert out32.dtype == np.float32
    np.testing.assert_array_equal(out32, out64.astype(np.float32))


def test_no_stage_declared_changes_no_pixel():
    expected = np.random.default_rng(10).random((3, 5)) * 50.0
    np.testing.assert_array_equal(DetectorNoise()(expected, np.random.default_rng(0)), expected)


def test_full_well_clips_charge_before_read_noise():
    capacity_e = 2000.0
    levels = np.array([10.0, 1.0e5])
    samples = DetectorNoise(shot=ShotNoise(), full_well=FullWell(capacity_e))(
        np.broadcast_to(levels, (1000, 2)), np.random.default_rng(11)
    )
    assert np.all(samples[:, 1] == capacity_e) and samples[:, 0].max() < capacity_e
    unclipped = DetectorNoise(shot=ShotNoise())(np.broadcast_to(levels, (1000, 2)), np.random.default_rng(11))
    np.testing.assert_array_equal(samples[:, 0], unclipped[:, 0])
    # Read noise comes after the clip: a saturated pixel keeps the full read-noise variance.
    sigma_e = 3.0
    read = DetectorNoise(shot=ShotNoise(), full_well=FullWell(capacity_e), read=ReadNoise(sigma_e))
    sat = read(np.full(N_REPEATS, 1.0e5), np.random.default_rng(12)).reshape(-1, 1)
    _assert_moments(sat, np.array([capacity_e]), np.array([sigma_e**2]), np.zeros(1), sigma_e)
    np.testing.assert_array_equal(clip_full_well([1.0, 5.0, 9.0], 5.0), [1.0, 5.0, 5.0])


def test_adc_gives_integer_codes_inside_its_range():
    bits = 10
    noise = DetectorNoise(read=ReadNoise(20.0), gain=Gain(1.0, 5.0), adc=Adc(bits))
    out = noise(np.array([0.0, 500.0, 5000.0]).repeat(2000), np.random.default_rng(13))
    assert np.all(out == np.rint(out))
    assert out.min() == 0.0 and out.max() == 2**bits - 1
    np.testing.assert_array_equal(quantise_adc([-3.2, 0.4, 0.6, 2.5, 3.5, 7e9], 3), [0, 0, 1, 2, 4, 7])


def test_adc_adds_one_twelfth_adu2_when_smooth():
    """Read noise of 1.5 ADU makes the input smooth on the code scale, so rounding adds 1/12 ADU^2."""
    sigma_e, gain, offset = 3.0, 2.0, 50.0
    levels = np.array([20.0, 300.0])
    noise = DetectorNoise(shot=ShotNoise(), read=ReadNoise(sigma_e), gain=Gain(gain, offset), adc=Adc(12))
    mean, var = noise.moments(levels)
    np.testing.assert_allclose(var, (levels + sigma_e**2) / gain**2 + 1.0 / 12.0, rtol=1e-15)
    samples = noise(np.broadcast_to(levels, (N_REPEATS, 2)), np.random.default_rng(14))
    _assert_moments(samples, mean, var, levels, sigma_e)


def test_generators_match_their_formulas():
    np.testing.assert_allclose(electrons_to_adu([0.0, 10.0], 2.5, 7.0), [7.0, 11.0], rtol=1e-15)
    counts = shot_noise(np.full(10, 3.0), np.random.default_rng(15))
    np.testing.assert_array_equal(counts, np.random.default_rng(15).poisson(np.full(10, 3.0)))
    np.testing.assert_array_equal(poisson_gaussian_variance([1.0, 4.0], 2.0, 1.0, shot=False), [4.0, 4.0])


def test_from_tables_builds_the_declared_stages_and_rejects_unknown_ones():
    noise = DetectorNoise.from_tables({"shot": {}, "read": {"sigma_e": 3}, "gain": {"e_per_adu": 2.0}})
    assert noise == DetectorNoise(shot=ShotNoise(), read=ReadNoise(3.0), gain=Gain(2.0))
    assert [type(s) for s in noise.stages] == [ShotNoise, ReadNoise, Gain]
    with pytest.raises(ValueError, match="unknown detector-noise stage 'dark'.*valid stages: background, shot"):
        DetectorNoise.from_tables({"dark": {}})
    with pytest.raises(ValueError, match="unknown field.*sigma.*valid fields: sigma_e"):
        DetectorNoise.from_tables({"read": {"sigma": 3.0}})
    with pytest.raises(ValueError, match="stage 'read' needs the fields sigma_e"):
        DetectorNoise.from_tables({"read": {}})


# The SNR definition


def _gaussian_spot(w_px: float, centre_xy: tuple[float, float], size: int = 32) -> np.ndarray:
    """Pixel-integrated Gaussian of 1/e^2 radius ``w_px`` normalised to 1 over the plane, indexed [row, col]."""
    s = w_px / 2.0
    edges = np.arange(size + 1) - 0.5
    fx = np.diff(0.5 * erf((edges - centre_xy[0]) / (s * math.sqrt(2.0))))
    fy = np.diff(0.5 * erf((edges - centre_xy[1]) / (s * math.sqrt(2.0))))
    return fy[:, None] * fx[None, :]


def test_photons_for_snr_round_trips_with_snr_db_of():
    fraction = np.array([1e-3, 0.05, 0.3, 1.0])
    snr_db = np.broadcast_to(np.linspace(-10.0, 60.0, 71)[:, None], (71, fraction.size))
    for background_e, read_e in [(0.0, 0.0), (2.0, 3.0), (100.0, 10.0)]:
        signal = photons_for_snr(snr_db, fraction, background_e, read_e)
        np.testing.assert_allclose(snr_db_of(signal, fraction, background_e, read_e), snr_db, rtol=0, atol=1e-12)
        np.testing.assert_allclose(photons_for_snr(snr_db_of(signal, fraction, background_e, read_e), fraction,
                                                   background_e, read_e), signal, rtol=1e-12)


def test_peak_snr_closed_forms():
    # Without background and read noise SNR = sqrt(S_peak): 20 dB needs 100 e- in the peak pixel.
    assert photons_for_snr(20.0, 0.25, 0.0, 0.0) == pytest.approx(400.0, rel=1e-14)
    # 0 dB means S = sqrt(S + B + s^2): with B + s^2 = 11, S = (1 + sqrt(45)) / 2.
    assert photons_for_snr(0.0, 1.0, 2.0, 3.0) == pytest.approx((1.0 + math.sqrt(45.0)) / 2.0, rel=1e-14)
    assert peak_snr(100.0, 2.0, 3.0) == pytest.approx(100.0 / math.sqrt(111.0), rel=1e-15)
    # Background free: peak dB = total dB + 10 log10(peak_fraction).
    signal, fraction = np.array([10.0, 1e3, 1e6]), 0.04
    np.testing.assert_allclose(snr_db_of(signal, fraction, 0.0, 0.0),
                               total_snr_db_of(signal, 1, 0.0, 0.0) + 10.0 * math.log10(fraction), atol=1e-12)


def test_measured_peak_snr_of_noisy_repeats_matches_request():
    """Noisy repeats of a Gaussian spot's brightest pixel: (mean - B) / std reproduces the requested SNR."""
    background_e, read_e, n = 2.0, 3.0, 200_000
    image = _gaussian_spot(3.0, (15.3, 16.1))
    fraction = float(peak_fraction_of(image))
    snr_db = np.array([5.0, 17.5, 30.0])
    signal = photons_for_snr(snr_db, fraction, background_e, read_e)
    windows = expected_electrons(np.broadcast_to(image, (3, 32, 32)), signal, background_e)
    peak = np.unravel_index(np.argmax(image), image.shape)
    lam = windows[:, peak[0], peak[1]]
    np.testing.assert_allclose(lam - background_e, fraction * signal, rtol=1e-14)
    samples = DetectorNoise(shot=ShotNoise(), read=ReadNoise(read_e))(
        np.broadcast_to(lam, (n, 3)), np.random.default_rng(16)
    )
    measured = 20.0 * np.log10((samples.mean(axis=0) - background_e) / samples.std(axis=0, ddof=1))
    snr = 10.0 ** (snr_db / 20.0)
    # dB error = 20 log10(e) * relative error; std's relative error is half the variance's.
    rel_sd = np.sqrt(1.0 / (n * snr**2) + (_var_rel_sd(n, lam, read_e) / 2.0) ** 2)
    assert np.all(np.abs(measured - snr_db) < Z * 20.0 / math.log(10.0) * rel_sd), (measured, snr_db)


# Bad input: a ValueError that names the argument

_RNG = np.random.default_rng(0)
BAD_INPUTS = [
    ("expected_e", lambda: shot_noise([1.0, -0.5], _RNG)),
    ("expected_e", lambda: shot_noise([1.0, np.nan], _RNG)),
    ("expected_e", lambda: DetectorNoise(shot=ShotNoise())(np.array([[np.inf]]), _RNG)),
    ("expected_e", lambda: DetectorNoise().variance(-1.0)),
    ("expected_e", lambda: poisson_gaussian_variance(-1.0)),
    ("read_noise_e", lambda: read_noise([1.0], -1.0, _RNG)),
    ("read_noise_e", lambda: poisson_gaussian_variance(1.0, np.nan)),
    ("read.sigma_e", lambda: ReadNoise(-0.1)),
    ("read.sigma_e", lambda: ReadNoise(float("nan"))),
    ("gain.e_per_adu", lambda: Gain(0.0)),
    ("gain.e_per_adu", lambda: Gain(-2.0)),
    ("gain.e_per_adu", lambda: Gain(float("inf"))),
    ("gain.offset_adu", lambda: Gain(1.0, -1.0)),
    ("gain_e_per_adu", lambda: electrons_to_adu([1.0], 0.0)),
    ("gain_e_per_adu", lambda: poisson_gaussian_variance(1.0, 1.0, -1.0)),
    ("background.level_e", lambda: Background(-1.0)),
    ("full_well.capacity_e", lambda: FullWell(0.0)),
    ("adc.bits", lambda: Adc(0)),
    ("adc.bits", lambda: Adc(25)),
    ("adc.bits", lambda: Adc(12.0)),
    ("bits", lambda: quantise_adc([1.0], 40)),
    ("electrons", lambda: read_noise([np.nan], 1.0, _RNG)),
    ("signal_e", lambda: expected_electrons(np.ones((2, 4, 4)), [1.0, -1.0])),
    ("signal_e", lambda: expected_electrons(np.ones((2, 4, 4)), [1.0, 2.0, 3.0])),
    ("intensity", lambda: expected_electrons(np.full((4, 4), -1.0), 1.0)),
    ("shot", lambda: DetectorNoise(shot=ReadNoise(1.0))),
    ("dtype", lambda: DetectorNoise()(np.ones(3), _RNG, dtype=np.int32)),
    ("snr_db", lambda: photons_for_snr(np.nan, 0.1)),
    ("peak_fraction", lambda: photons_for_snr(10.0, 0.0)),
    ("peak_fraction", lambda: photons_for_snr(10.0, 1.5)),
    ("background_e", lambda: photons_for_snr(10.0, 0.1, -2.0)),
    ("read_noise_e", lambda: photons_for_snr(10.0, 0.1, 2.0, -3.0)),
    ("signal_e", lambda: snr_db_of(0.0, 0.1)),
    ("peak_fraction", lambda: snr_db_of(100.0, np.inf)),
    ("n_pixels", lambda: total_snr_db_of(100.0, 0.5)),
]


@pytest.mark.parametrize("argument, call", BAD_INPUTS, ids=[f"{i}-{a}" for i, (a, _) in enumerate(BAD_INPUTS)])
def test_bad_input_raises_value_error_naming_the_argument(argument, call):
    with pytest.raises(ValueError, match=rf"\b{argument}\b"):
        call()


def test_non_generator_rng_is_refused():
    with pytest.raises(TypeError, match="rng = .* object: must be a numpy.random.Generator"):
        DetectorNoise(shot=ShotNoise())(np.ones(3), 0)
