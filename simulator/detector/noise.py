"""Poisson-Gaussian detector noise: the explicit generators and the closed-form moments.

The model of one pixel, in the order the pipeline (:class:`simulator.detector.stages.DetectorNoise`)
applies it::

    lambda = signal_e * intensity + background_e        expected photo-electrons      [e-]
    n      ~ Poisson(lambda)                            shot noise                     [e-]
    n      = min(n, full_well_e)                        charge saturation              [e-]
    e      = n + read_noise_e * N(0, 1)                 read noise                     [e-]
    a      = e / gain_e_per_adu + offset_adu            conversion gain and bias       [ADU]
    a      = clip(round(a), 0, 2**bits - 1)             ADC quantisation, saturation   [ADU]

so that, without saturation and quantisation,

    E[a]   = lambda / g + offset,        Var[a] = (lambda + sigma_r^2) / g^2.

Every function here works elementwise on arrays of any shape (a window batch ``(B, H, W)`` indexed
``[sample, row, col]``, or a ``(2048, 2048)`` frame indexed ``[row, col]``), computes in float64 and
returns float64. Every stochastic function takes an explicit ``numpy.random.Generator``; for a given
generator state the draws fill the array in C order, so the same seed gives the same bytes.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .. import validate

#: Largest expected photo-electron count per pixel accepted: far above any full well, and well inside the
#: range where NumPy's Poisson sampler is defined (about 9.2e18).
MAX_EXPECTED_E = 1e15

#: Largest ADC bit depth: every ADC code up to ``2**24 - 1`` is an integer that float32 holds exactly.
MAX_ADC_BITS = 24


def _per_image(name: str, value: ArrayLike, leading_shape: tuple[int, ...]) -> np.ndarray:
    """Broadcast a scalar or a per-image array of shape ``leading_shape`` over the two pixel axes."""
    array = validate.array(name, value, 0.0)
    if array.ndim and array.shape != leading_shape[len(leading_shape) - array.ndim :]:
        raise ValueError(
            f"{name} must be a scalar or have one value per image, shape {leading_shape}; got shape {array.shape}"
        )
    return array[..., None, None]


def expected_electrons(intensity: ArrayLike, signal_e: ArrayLike, background_e: ArrayLike = 0.0) -> np.ndarray:
    """Expected photo-electrons per pixel of a spot image on a uniform background.

    Parameters
    ----------
    intensity : array_like, shape (..., H, W)
        Pixel-integrated intensity, normalised so that the whole image plane sums to 1 (a window holds its
        energy fraction), indexed ``[..., row, col]``; finite and >= 0.
    signal_e : float or array_like, shape (...)
        Total signal photo-electrons of the whole spot (over the whole image plane), one per image; >= 0.
    background_e : float or array_like, shape (...)
        Expected background photo-electrons per pixel, one per image; >= 0.

    Returns
    -------
    numpy.ndarray, float64, shape (..., H, W)
        ``signal_e * intensity + background_e`` in e-.
    """
    image = validate.array("intensity", intensity, 0.0)
    if image.ndim < 2:
        raise ValueError(f"intensity must have at least 2 axes (..., H, W); got shape {image.shape}")
    leading = image.shape[:-2]
    return image * _per_image("signal_e", signal_e, leading) + _per_image("background_e", background_e, leading)


def shot_noise(expected_e: ArrayLike, rng: np.random.Generator) -> np.ndarray:
    """Draw Poisson photo-electron counts with the given expected values.

    Parameters
    ----------
    expected_e : array_like, any shape
        Expected photo-electrons per pixel (signal + background), finite, in [0, 1e15].
    rng : numpy.random.Generator
        Source of randomness; one Poisson draw per element, in C order.

    Returns
    -------
    numpy.ndarray, float64, same shape
        Integer-valued counts in e-.
    """
    lam = validate.array("expected_e", expected_e, 0.0, MAX_EXPECTED_E)
    return validate.generator("rng", rng).poisson(lam).astype(np.float64)


def read_noise(electrons: ArrayLike, read_noise_e: ArrayLike, rng: np.random.Generator) -> np.ndarray:
    """Add zero-mean Gaussian read noise.

    Parameters
    ----------
    electrons : array_like, any shape
        Charge per pixel in e-, finite (any sign: the stage may follow another additive stage).
    read_noise_e : float or array_like broadcastable to ``electrons``
        Read-noise standard deviation in e- rms, finite and >= 0 (an array gives e.g. one value per image
        when shaped ``(B, 1, 1)``).
    rng : numpy.random.Generator
        Source of randomness; one standard-normal draw per output element, in C order, also where the
        standard deviation is 0, so the draws do not depend on the values of ``read_noise_e``.

    Returns
    -------
    numpy.ndarray, float64, the broadcast shape
        ``electrons + read_noise_e * N(0, 1)`` in e-.
    """
    charge = validate.array("electrons", electrons)
    sigma = validate.array("read_noise_e", read_noise_e, 0.0)
    try:
        shape = np.broadcast_shapes(charge.shape, sigma.shape)
    except ValueError as error:
        raise ValueError(
            f"read_noise_e of shape {sigma.shape} does not broadcast to electrons of shape {charge.shape}"
        ) from error
    return charge + sigma * validate.generator("rng", rng).standard_normal(shape)


def clip_full_well(electrons: ArrayLike, full_well_e: float) -> np.ndarray:
    """Saturate the collected charge at the full-well capacity (``min(electrons, full_well_e)``), in e-."""
    charge = validate.array("electrons", electrons)
    capacity = float(validate.array("full_well_e", full_well_e, 0.0, low_open=True))
    return np.minimum(charge, capacity)


def electrons_to_adu(electrons: ArrayLike, gain_e_per_adu: ArrayLike, offset_adu: ArrayLike = 0.0) -> np.ndarray:
    """Convert charge to ADU: ``electrons / gain_e_per_adu + offset_adu``.

    ``gain_e_per_adu`` is the conversion gain in e- per ADU, finite and > 0; ``offset_adu`` the bias level
    in ADU, finite and >= 0 (a bias keeps negative read-noise excursions inside an ADC's range).
    """
    charge = validate.array("electrons", electrons)
    gain = validate.array("gain_e_per_adu", gain_e_per_adu, 0.0, low_open=True)
    offset = validate.array("offset_adu", offset_adu, 0.0)
    return charge / gain + offset


def quantise_adc(adu: ArrayLike, bits: int) -> np.ndarray:
    """Quantise to ADC codes: round to the nearest integer (ties to even) and clip to ``[0, 2**bits - 1]``.

    ``bits`` is an integer in [1, 24]. The result is float64 and integer-valued; every code is exact in
    float32 as well.
    """
    signal = validate.array("adu", adu)
    depth = validate.integer("bits", bits, 1, MAX_ADC_BITS)
    return np.clip(np.rint(signal), 0.0, float(2**depth - 1))


def poisson_gaussian_mean(
    expected_e: ArrayLike, gain_e_per_adu: ArrayLike = 1.0, offset_adu: ArrayLike = 0.0
) -> np.ndarray:
    """Mean of the unsaturated output, ``expected_e / gain_e_per_adu + offset_adu`` (ADU; e- at gain 1).

    Shot and read noise have zero-mean fluctuations, and ties-to-even rounding adds no bias for a
    distribution that is smooth on the 1 ADU scale, so this is also the mean of quantised output there.
    """
    lam = validate.array("expected_e", expected_e, 0.0, MAX_EXPECTED_E)
    gain = validate.array("gain_e_per_adu", gain_e_per_adu, 0.0, low_open=True)
    offset = validate.array("offset_adu", offset_adu, 0.0)
    return lam / gain + offset


def poisson_gaussian_variance(
    expected_e: ArrayLike,
    read_noise_e: ArrayLike = 0.0,
    gain_e_per_adu: ArrayLike = 1.0,
    *,
    shot: bool = True,
) -> np.ndarray:
    """Closed-form variance of the unsaturated, unquantised output given the expected image.

    Parameters
    ----------
    expected_e : array_like, any shape
        Expected photo-electrons per pixel, signal + background (lambda), finite, in [0, 1e15].
    read_noise_e : float or array_like, broadcastable
        Read-noise standard deviation sigma_r in e- rms, >= 0.
    gain_e_per_adu : float or array_like, broadcastable
        Conversion gain g in e- per ADU, > 0 (1 gives the variance in e-^2).
    shot : bool
        Whether Poisson shot noise is on (off: the expected image passes through without it).

    Returns
    -------
    numpy.ndarray, float64, the broadcast shape
        ``(lambda + sigma_r**2) / g**2`` in ADU^2 (``sigma_r**2 / g**2`` without shot noise). This is the
        variance a Gaussian approximation of the likelihood, or its Fisher information, uses.
    """
    lam = validate.array("expected_e", expected_e, 0.0, MAX_EXPECTED_E)
    sigma = validate.array("read_noise_e", read_noise_e, 0.0)
    gain = validate.array("gain_e_per_adu", gain_e_per_adu, 0.0, low_open=True)
    return ((lam if shot else 0.0) + sigma**2) / gain**2 + np.zeros_like(lam)
