"""The Cramer-Rao bound against closed forms (Thompson 2002, Mortensen 2010) and its scaling laws."""
from __future__ import annotations

import math

import numpy as np
import pytest

from estimator.bound import covariance_from_fisher, crlb

P, W0_OVER_R = 1.5, 0.4
# Unaberrated, untruncated Gaussian beam: the focal spot is a Gaussian of 1/e^2 radius 2 p / (pi a), so
# its standard deviation is half of it; a = 1 px pixels.
S_PX = P / (math.pi * W0_OVER_R)
SA2 = S_PX**2 + 1.0 / 12.0
CENTRES = np.array([[15.5, 15.5], [15.0, 15.0], [15.3, 15.8]])


@pytest.fixture(scope="module")
def model():
    from simulator.optics import SpotModel

    return SpotModel(P, W0_OVER_R, window=32)


def test_crlb_pure_shot_noise_matches_thompson_pixelation_formula(model):
    """sigma_x^2 = (s^2 + a^2/12) / N without background and read noise, within 1 %.

    The formula is the first-order pixelation correction; the pixel-integrated Gaussian's exact Poisson
    information differs at higher order in (a/s)^2 and the window holds all but ~1e-7 of the energy (s =
    1.19 px, window 32). Measured ratio: 0.99999 at every sub-pixel phase.
    """
    n = 1e4
    bound = crlb(np.zeros((3, 5)), CENTRES, n, 0.0, 0.0, model=model)
    np.testing.assert_allclose(bound.sigma_x**2 / (SA2 / n), 1.0, rtol=0.01)
    np.testing.assert_allclose(bound.sigma_y**2 / (SA2 / n), 1.0, rtol=0.01)
    np.testing.assert_allclose(bound.sigma_r, np.hypot(bound.sigma_x, bound.sigma_y), rtol=1e-15)
    # A symmetric spot: no x-y correlation of the bound.
    corr = bound.covariance[:, 0, 1] / (bound.sigma_x * bound.sigma_y)
    assert np.all(np.abs(corr) < 1e-6)


@pytest.mark.parametrize("background_e", [1.0, 10.0, 100.0])
def test_crlb_with_background_matches_mortensen(model, background_e):
    """Mortensen et al. 2010 (MLE): sigma^2 = s_a^2/N (1 + 4 tau + sqrt(2 tau / (1 + 4 tau))), within 10 %.

    Mortensen's square-root term is an interpolation of a numerical integral, not exact; here the
    background is also a fitted parameter and the spot is pixelated. Measured: 2.1 to 3.3 % below it.
    """
    n = 1e4
    tau = 2 * math.pi * SA2 * background_e / n
    expected = SA2 / n * (1 + 4 * tau + math.sqrt(2 * tau / (1 + 4 * tau)))
    bound = crlb(np.zeros((3, 5)), CENTRES, n, background_e, 0.0, model=model)
    np.testing.assert_allclose(bound.sigma_x**2 / expected, 1.0, rtol=0.10)
    np.testing.assert_allclose(bound.sigma_y**2 / expected, 1.0, rtol=0.10)


def test_crlb_scales_as_inverse_sqrt_n_in_shot_noise_limit(model):
    """Without background and read noise F = D G D with D = diag(sqrt N, sqrt N, 1/sqrt N, 1/sqrt N): exact.

    An aberrated spot (no symmetry to help). Tolerance 1e-6: the variance floor of pixels where the
    float32 model underflows to zero breaks the scaling of the background column only.
    """
    seidel = np.array([[1.0, 2.5, -1.5, 0.7, 1.2]] * 2)
    centres = np.array([[14.2, 16.7]] * 2)
    bound = crlb(seidel, centres, np.array([1e3, 1e5]), 0.0, 0.0, model=model)
    np.testing.assert_allclose(bound.sigma_x[0] / bound.sigma_x[1], 10.0, rtol=1e-6)
    np.testing.assert_allclose(bound.sigma_y[0] / bound.sigma_y[1], 10.0, rtol=1e-6)


def test_crlb_grows_with_read_noise_and_becomes_proportional_to_it(model):
    """Monotone in sigma_r; once sigma_r^2 dominates every pixel's variance, sigma is proportional to it."""
    read = np.array([0.0, 1.0, 3.0, 10.0, 100.0, 200.0])
    k = read.size
    bound = crlb(np.zeros((k, 5)), np.full((k, 2), 15.3), 2e3, 2.0, read, model=model)
    assert np.all(np.diff(bound.sigma_r) > 0)
    # sigma_r^2 = 1e4 to 4e4 e-^2 against a peak of ~2e3 * 0.1 e-: proportional within 1 %.
    np.testing.assert_allclose(bound.sigma_r[-1] / bound.sigma_r[-2], 2.0, rtol=0.01)


def test_crlb_does_not_depend_on_gain(model):
    seidel, centres = np.array([[0.5, -1.0, 2.0, 0.3, -0.4]]), np.array([[16.1, 15.2]])
    a = crlb(seidel, centres, 5e3, 2.0, 3.0, gain_e_per_adu=1.0, model=model)
    b = crlb(seidel, centres, 5e3, 2.0, 3.0, gain_e_per_adu=4.0, model=model)
    np.testing.assert_array_equal(a.fisher, b.fisher)


def test_crlb_default_model_is_the_dataset_optics(model):
    """``model=None`` builds the data set's SpotModel (p = 1.5, w0/R = 0.4, window 32, no stop)."""
    seidel, centres = np.array([[0.5, -1.0, 2.0, 0.3, -0.4]]), np.array([[16.1, 15.2]])
    a = crlb(seidel, centres, 5e3, 2.0, 3.0)
    b = crlb(seidel, centres, 5e3, 2.0, 3.0, model=model)
    np.testing.assert_allclose(a.fisher, b.fisher, rtol=1e-12)


def test_covariance_of_singular_fisher_is_infinite():
    fisher = np.zeros((2, 4, 4))
    fisher[0] = np.diag([1.0, 1.0, 1.0, 1.0])
    fisher[1] = np.diag([0.0, 1.0, 1.0, 1.0])  # zero flux: x not identifiable
    cov = covariance_from_fisher(fisher)
    np.testing.assert_allclose(cov[0], np.eye(4))
    assert np.all(np.isinf(np.diagonal(cov[1])))


@pytest.mark.parametrize(
    "kwargs, name",
    [({"signal_e": 0.0}, "signal_e"), ({"background_e": -1.0}, "background_e"),
     ({"read_noise_e": np.nan}, "read_noise_e"), ({"gain_e_per_adu": 0.0}, "gain_e_per_adu"),
     ({"signal_e": np.ones(3)}, "signal_e")],
)
def test_crlb_bad_argument_raises_naming_it(model, kwargs, name):
    args = {"signal_e": 1e3, "background_e": 2.0, "read_noise_e": 3.0, "gain_e_per_adu": 1.0, **kwargs}
    with pytest.raises(ValueError, match=name):
        crlb(np.zeros((1, 5)), [[15.0, 15.0]], model=model, **args)


def test_crlb_non_finite_seidel_raises(model):
    with pytest.raises(ValueError, match="seidel"):
        crlb(np.array([[np.nan, 0, 0, 0, 0]]), [[15.0, 15.0]], 1e3, 2.0, 3.0, model=model)
