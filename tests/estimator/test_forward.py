"""The fit-time forward model that keeps each spot's pupil field and re-evaluates only the shift
(``estimator.forward.ShiftForward``, ``MaximumLikelihood(forward="shift")``)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from stat_checks import check_mean, check_sd

from estimator import Flag
from estimator.bound import crlb
from estimator.forward import FullForward, ShiftForward
from estimator.mle import MaximumLikelihood
from simulator.optics import Numerics, SpotModel

FOUR_PI = 4 * math.pi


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
    np.testing.assert_array_equal(lean.value(idx, xy), got)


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
