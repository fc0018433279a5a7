"""The fit-time forward models: each spot's pupil field kept and only the shift re-evaluated
(``estimator.forward.ShiftForward``, ``MaximumLikelihood(forward="shift")``), and each spot's intensity
sampled once on a fine grid and interpolated (``estimator.forward.GridForward``, the default)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from stat_checks import check_mean, check_sd

from estimator import Flag
from estimator.bound import crlb
from estimator.forward import FullForward, GridForward, ShiftForward, grid_oversampling
from estimator.mle import MaximumLikelihood
from simulator.optics import Numerics, SpotModel

FOUR_PI = 4 * math.pi


def rounding_tol(dtype: str, scale: float) -> float:
    """How far two evaluations of the same products in another batching may differ: BLAS rounds a spot's
    rows in a product of another shape differently on some CPUs (AVX2 without AVX-512: measured up to 1e-7
    of the peak in float32 and 2e-16 in float64 below), so "the same bytes" holds only to the dtype's rounding."""
    return (1e-5 if dtype == "float32" else 1e-12) * scale


def _cog(images: np.ndarray) -> np.ndarray:
    total = images.sum(axis=(1, 2))
    ar = np.arange(images.shape[-1])
    return np.stack([(images.sum(axis=1) * ar).sum(axis=1) / total, (images.sum(axis=2) * ar).sum(axis=1) / total], 1)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_shift_forward_equals_the_spot_model_over_the_data_set_range(dtype):
    """The data set's optics (p = 1.5, w0/R = 0.4, 32 x 32, N = 96), Seidel uniform in +-4 pi, random
    azimuths, positions up to 2 px beyond the window: the same pixels as the spot model to 1e-3 of the
    peak and the same centroid to 1e-4 px (measured 7e-7 of the peak and 1.2e-6 px in float32: the same
    products in another order), the (x, y) Jacobian to 1e-3 of its largest value."""
    rng = np.random.default_rng(13)
    b = 12
    model = SpotModel(1.5, 0.4, numerics=Numerics(dtype=dtype, alias_tolerance=1e-4))
    seidel = rng.uniform(-FOUR_PI, FOUR_PI, (b, 5))
    azimuth = rng.uniform(-math.pi, math.pi, b)
    xy = rng.uniform(-2.5, 33.5, (b, 2))
    xy[: b // 2] = 15.5 + rng.uniform(-6.0, 6.0, (b // 2, 2))
    idx = np.arange(b)
    full, shift = FullForward(model, seidel, azimuth), ShiftForward(model, seidel, azimuth, chunk=5)
    ref, got = full.value(idx, xy), shift.value(idx, xy)
    peak = ref.max(axis=(1, 2))
    assert np.all(np.abs(got - ref).max(axis=(1, 2)) <= 1e-3 * peak)
    assert np.abs(_cog(got[: b // 2]) - _cog(ref[: b // 2])).max() < 1e-4
    jac_ref, jac = full.jacobian(idx, xy), shift.jacobian(idx, xy)
    scale = np.abs(jac_ref).max(axis=(2, 3), keepdims=True)
    assert np.all(np.abs(jac - jac_ref) <= 1e-3 * scale)
    # The Jacobian from remembered products (the point just evaluated) equals a fresh one, and fields
    # computed per call (no memory kept) give the same bytes.
    lean = ShiftForward(model, seidel, azimuth, chunk=5, cache_bytes=0, field_bytes=0)
    fresh = lean.jacobian(idx, xy)
    np.testing.assert_allclose(jac, fresh, rtol=0, atol=1e-6 * scale.max())
    np.testing.assert_allclose(lean.value(idx, xy), got, rtol=0, atol=rounding_tol(dtype, peak.max()))


def test_mle_with_the_shift_forward_reaches_the_bound():
    """200 noisy repeats of one aberrated ~20 dB spot (16 px window, 48 pupil samples): the mean error zero
    within its normal bound (standard error sigma / sqrt(n), false-failure probability 1e-4: ~4 standard
    errors), the standard deviation per axis the bound within its chi-square interval (1e-3: about +-16 %)
    and the reported sigma the bound to 2 %; on 10 of the windows the positions equal the full model's fits
    to 0.05 of the bound (both stop within ltol = 1e-6 of the maximum)."""
    rng = np.random.default_rng(77)
    n = 200
    small = dict(window=16, numerics=Numerics(pupil_samples=48))
    shift = MaximumLikelihood(forward="shift", **small)
    seidel = np.array([0.8, 1.5, -1.0, 0.5, 0.6])
    truth = np.array([7.3, 7.8])
    image = shift.model(seidel[None], truth[None])[0]
    windows = rng.poisson(np.broadcast_to(5e3 * image + 2.0, (n, 16, 16))) + rng.normal(0.0, 3.0, (n, 16, 16))
    priors = np.tile(seidel, (n, 1))
    result = shift.estimate(windows, priors)
    assert not (result.flags & int(Flag.FALLBACK | Flag.NOT_CONVERGED)).any()
    bound = crlb(seidel[None], truth[None], 5e3, 2.0, 3.0, model=shift.model)
    sigma = np.array([bound.sigma_x[0], bound.sigma_y[0]])
    err = result.xy - truth
    check_mean(err, 0.0, sd=sigma, p_false=1e-4)
    check_sd(err, sigma, p_false=1e-3)
    np.testing.assert_allclose(result.sigma_xy.mean(axis=0) / sigma, 1.0, atol=0.02)
    full = MaximumLikelihood(**small).estimate(windows[:10], priors[:10])
    assert np.all(np.abs(full.xy - result.xy[:10]) < 0.05 * sigma)


def test_forward_option_is_checked():
    with pytest.raises(ValueError, match="forward"):
        MaximumLikelihood(forward="fourier")


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_grid_forward_equals_the_spot_model_over_the_data_set_range(dtype):
    """The data set's optics, Seidel uniform in +-4 pi, random azimuths, positions within 6 px of the
    centre (some beyond the grid's reach, so those grids are rebuilt) and up to 2 px beyond the window:
    the pixels within 1e-5 of the spot's peak of the spot model's (measured 8e-7), the centroid within 1e-5 px
    (the issue's bound is 1e-4 px and 1e-3 of the peak), the (x, y) Jacobian within 1e-4 of its largest
    value (measured 4e-6); ``stacked`` is the value and the Jacobian in one array."""
    rng = np.random.default_rng(21)
    b = 16
    model = SpotModel(1.5, 0.4, numerics=Numerics(dtype=dtype, alias_tolerance=1e-4))
    seidel = rng.uniform(-FOUR_PI, FOUR_PI, (b, 5))
    azimuth = rng.uniform(-math.pi, math.pi, b)
    xy = 15.5 + rng.uniform(-6.0, 6.0, (b, 2))
    xy[:3] = rng.uniform(-2.5, 33.5, (3, 2))
    idx = np.arange(b)
    full, grid = FullForward(model, seidel, azimuth), GridForward(model, seidel, azimuth)
    assert grid.r == grid_oversampling(model) == 2
    centred = np.full((b, 2), 15.5)
    grid.value(idx, centred)
    got, ref = grid.value(idx, xy), full.value(idx, xy)
    assert grid.builds > b                      # some positions lay beyond the first grids' reach
    peak = full.value(idx, centred).max(axis=(1, 2))   # the spot's own peak (some lie mostly outside)
    assert np.all(np.abs(got - ref).max(axis=(1, 2)) <= 1e-5 * peak)
    assert np.abs(_cog(got[3:]) - _cog(ref[3:])).max() < 1e-5
    jac_ref = full.jacobian(idx, xy)
    both = grid.stacked(idx, xy)
    scale = np.abs(jac_ref).max(axis=(2, 3), keepdims=True)
    assert np.all(np.abs(both[:, 1:] - jac_ref) <= 1e-4 * scale)
    np.testing.assert_allclose(both[:, 0], grid.value(idx, xy), rtol=0, atol=rounding_tol(dtype, peak.max()))
    np.testing.assert_allclose(both[:, 1:], grid.jacobian(idx, xy), rtol=0, atol=rounding_tol(dtype, scale.max()))


@pytest.mark.parametrize("optics", [(1.0, 0.5, True, 24), (0.8, 0.4, False, 32), (3.0, 0.6, False, 16)])
def test_grid_forward_follows_other_optics(optics):
    """A hard stop, an undersampled spot (p = 0.8: 4 samples per pixel chosen) and a wide one in a small
    window: the same pixels as the spot model to 1e-5 of the peak."""
    p, a, stop, window = optics
    rng = np.random.default_rng(5)
    b = 6
    model = SpotModel(p, a, window=window, stop=stop, numerics=Numerics(pupil_samples=128, alias_tolerance=1e-4))
    seidel = rng.uniform(-1.5, 1.5, (b, 5))
    azimuth = rng.uniform(-math.pi, math.pi, b)
    xy = (window - 1) / 2 + rng.uniform(-2.0, 2.0, (b, 2))
    idx = np.arange(b)
    got = GridForward(model, seidel, azimuth).value(idx, xy)
    ref = FullForward(model, seidel, azimuth).value(idx, xy)
    assert np.all(np.abs(got - ref).max(axis=(1, 2)) <= 1e-5 * ref.max(axis=(1, 2)))
    if p < 1:
        assert grid_oversampling(model) >= 3


def test_grid_forward_serves_one_spot_at_two_positions_in_one_call():
    """A spot named twice in one call (the fit's two start candidates) gets each position's pixels, even
    when they lie farther apart than one grid's reach."""
    model = SpotModel(1.5, 0.4)
    seidel = np.array([[1.0, -2.0, 0.5, 1.5, 0.3], [0.0, 1.0, 0.0, 0.0, 0.0]])
    azimuth = np.zeros(2)
    idx = np.array([0, 1, 0])
    xy = np.array([[9.0, 10.5], [15.5, 15.5], [22.3, 20.0]])
    got = GridForward(model, seidel, azimuth).value(idx, xy)
    ref = FullForward(model, seidel, azimuth).value(idx, xy)
    assert np.all(np.abs(got - ref).max(axis=(1, 2)) <= 1e-5 * ref.max(axis=(1, 2)))


def test_mle_forward_models_give_the_same_fits():
    """The default grid forward model and the full spot model fit the same noisy windows to the same
    positions, within 2e-2 of the bound (the default stops once the predicted gain of the likelihood is below
    1e-4, the full-model reference at 1e-9), with the same bound to 1e-3 (their pixels agree to 1e-6 of
    the peak)."""
    rng = np.random.default_rng(8)
    n = 12
    seidel = rng.uniform(-2.0, 2.0, (n, 5))
    truth = 15.5 + rng.uniform(-2.0, 2.0, (n, 2))
    grid = MaximumLikelihood()
    assert grid.forward == "grid"
    image = grid.model(seidel, truth)
    windows = rng.poisson(3e4 * image + 2.0) + rng.normal(0.0, 3.0, image.shape)
    fast = grid.fit(windows, seidel)
    full = MaximumLikelihood(forward="full", ltol=1e-9).fit(windows, seidel)
    sigma = np.sqrt(np.stack([full.covariance[:, 0, 0], full.covariance[:, 1, 1]], axis=1))
    assert np.all(fast.flags == full.flags)
    assert np.all(np.abs(fast.theta[:, :2] - full.theta[:, :2]) < 2e-2 * sigma)
    diag = np.arange(4)
    np.testing.assert_allclose(fast.covariance[:, diag, diag], full.covariance[:, diag, diag], rtol=1e-3)


def test_mle_fits_a_batch_in_chunks_like_at_once():
    """``batch_size`` only bounds memory: a batch fitted in chunks of 3 equals one fitted at once (to rounding)."""
    rng = np.random.default_rng(9)
    n = 8
    seidel = rng.uniform(-1.0, 1.0, (n, 5))
    truth = 15.5 + rng.uniform(-1.0, 1.0, (n, 2))
    one = MaximumLikelihood(batch_size=n)
    image = one.model(seidel, truth)
    windows = rng.poisson(5e3 * image + 2.0) + rng.normal(0.0, 3.0, image.shape)
    windows[2] = 0.0                           # an empty window among them: flagged, not fitted
    a, b = one.fit(windows, seidel), MaximumLikelihood(batch_size=3).fit(windows, seidel)
    # The float32 model's products round differently in a chunk of 3 than in one of 8 on some CPUs
    # (rounding_tol): positions agree within the fit's step tolerance, the rest to float32 rounding.
    np.testing.assert_allclose(a.theta[:, :2], b.theta[:, :2], rtol=0, atol=one.xtol_px)
    for field in ("theta", "start"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), rtol=1e-5, atol=1e-12)
    np.testing.assert_array_equal(np.isfinite(a.covariance), np.isfinite(b.covariance))
    fitted = np.isfinite(a.covariance).all(axis=(1, 2))           # the empty window's is not finite
    ca, cb = a.covariance[fitted], b.covariance[fitted]
    d = np.sqrt(np.abs(np.einsum("bii->bi", ca)))                  # each element against sqrt(C_ii C_jj)
    np.testing.assert_array_less(np.abs(ca - cb), 1e-5 * d[:, :, None] * d[:, None, :])
    for field in ("iterations", "flags"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert a.flags[2] & int(Flag.NO_SIGNAL)
