"""The signal-to-noise ratio of a spot, and the photon counts that realise a requested SNR.

Definition (peak SNR, an amplitude ratio; reasons in ``docs/noise.md``)::

    S_peak = peak_fraction * signal_e                 expected signal e- in the brightest pixel
    SNR    = S_peak / sqrt(S_peak + B + sigma_r^2)    signal over the noise standard deviation there
    SNR_dB = 20 log10(SNR)

with ``signal_e`` the total signal photo-electrons of the whole spot (over the whole image plane),
``peak_fraction`` the brightest pixel's share of it (the maximum of the pixel-integrated intensity
normalised to sum 1 over the plane), ``B`` the expected background e- per pixel and ``sigma_r`` the read
noise in e- rms. Everything is in photo-electrons, so the gain does not enter. All functions broadcast
their arguments elementwise and return float64.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .. import validate

#: Background of the synthetic data set, expected e- per pixel (dark charge and stray light in a closed
#: laser bench: a few e- per exposure).
DEFAULT_BACKGROUND_E = 2.0

#: Read noise of the synthetic data set, e- rms (typical of current scientific and machine-vision CMOS).
DEFAULT_READ_NOISE_E = 3.0


def _noise_floor(background_e: ArrayLike, read_noise_e: ArrayLike) -> np.ndarray:
    background = validate.array("background_e", background_e, 0.0)
    sigma = validate.array("read_noise_e", read_noise_e, 0.0)
    return background + sigma**2


def peak_snr(peak_signal_e: ArrayLike, background_e: ArrayLike, read_noise_e: ArrayLike) -> np.ndarray:
    """Linear peak SNR ``S_peak / sqrt(S_peak + B + sigma_r^2)`` of a pixel with expected signal ``S_peak``.

    ``peak_signal_e`` is in e-, > 0; ``background_e`` in e- per pixel, >= 0; ``read_noise_e`` in e- rms, >= 0.
    """
    peak = validate.array("peak_signal_e", peak_signal_e, 0.0, low_open=True)
    return peak / np.sqrt(peak + _noise_floor(background_e, read_noise_e))


def snr_db_of(
    signal_e: ArrayLike,
    peak_fraction: ArrayLike,
    background_e: ArrayLike = DEFAULT_BACKGROUND_E,
    read_noise_e: ArrayLike = DEFAULT_READ_NOISE_E,
) -> np.ndarray:
    """Peak SNR in dB of a spot with ``signal_e`` total photo-electrons (inverse of :func:`photons_for_snr`).

    Parameters
    ----------
    signal_e : array_like
        Total signal photo-electrons of the whole spot, > 0.
    peak_fraction : array_like
        Brightest pixel's share of the total intensity, in (0, 1].
    background_e : array_like
        Expected background e- per pixel, >= 0.
    read_noise_e : array_like
        Read noise in e- rms, >= 0.

    Returns
    -------
    numpy.ndarray, float64, the broadcast shape
        ``20 log10(S_peak / sqrt(S_peak + B + sigma_r^2))`` with ``S_peak = peak_fraction * signal_e``.
    """
    signal = validate.array("signal_e", signal_e, 0.0, low_open=True)
    fraction = validate.array("peak_fraction", peak_fraction, 0.0, 1.0, low_open=True)
    return 20.0 * np.log10(peak_snr(fraction * signal, background_e, read_noise_e))


def photons_for_snr(
    snr_db: ArrayLike,
    peak_fraction: ArrayLike,
    background_e: ArrayLike = DEFAULT_BACKGROUND_E,
    read_noise_e: ArrayLike = DEFAULT_READ_NOISE_E,
) -> np.ndarray:
    """Total signal photo-electrons of a spot whose peak SNR is ``snr_db``.

    Solves ``S^2 = s^2 (S + B + sigma_r^2)`` for the peak signal ``S`` with ``s = 10**(snr_db / 20)``;
    the positive root ``S = s^2 / 2 * (1 + sqrt(1 + 4 (B + sigma_r^2) / s^2))`` is a sum of positive terms,
    exact to rounding, and the total is ``S / peak_fraction``.

    Parameters
    ----------
    snr_db : array_like
        Requested peak SNR in dB, finite (any sign).
    peak_fraction : array_like
        Brightest pixel's share of the total intensity, in (0, 1] (e.g. :func:`peak_fraction_of`).
    background_e : array_like
        Expected background e- per pixel, >= 0.
    read_noise_e : array_like
        Read noise in e- rms, >= 0.

    Returns
    -------
    numpy.ndarray, float64, the broadcast shape
        Total signal photo-electrons of the whole spot (the ``signal_e`` of the data set), > 0.
    """
    snr2 = 10.0 ** (validate.array("snr_db", snr_db) / 10.0)
    fraction = validate.array("peak_fraction", peak_fraction, 0.0, 1.0, low_open=True)
    floor = _noise_floor(background_e, read_noise_e)
    peak = 0.5 * snr2 * (1.0 + np.sqrt(1.0 + 4.0 * floor / snr2))
    return peak / fraction


def total_snr_db_of(
    signal_e: ArrayLike,
    n_pixels: ArrayLike,
    background_e: ArrayLike = DEFAULT_BACKGROUND_E,
    read_noise_e: ArrayLike = DEFAULT_READ_NOISE_E,
) -> np.ndarray:
    """Total-signal SNR in dB, the "CCD equation" ``N / sqrt(N + n_pix (B + sigma_r^2))``, for comparison.

    ``signal_e`` (N, > 0) is the signal e- inside an aperture of ``n_pixels`` (>= 1) pixels. Without
    background and read noise it is ``sqrt(N)``, and the peak SNR in dB is this value plus
    ``10 log10(peak_fraction)`` (see ``docs/noise.md``).
    """
    signal = validate.array("signal_e", signal_e, 0.0, low_open=True)
    pixels = validate.array("n_pixels", n_pixels, 1.0)
    return 20.0 * np.log10(signal / np.sqrt(signal + pixels * _noise_floor(background_e, read_noise_e)))


def peak_fraction_of(intensity: ArrayLike) -> np.ndarray:
    """Brightest pixel's share of the total intensity, per image.

    ``intensity`` has shape (..., H, W), is finite and >= 0, and is normalised so that the whole image
    plane sums to 1 (the spot model's convention); returns the maximum over the last two axes, shape (...).
    """
    image = validate.array("intensity", intensity, 0.0)
    if image.ndim < 2:
        raise ValueError(f"intensity must have at least 2 axes (..., H, W); got shape {image.shape}")
    fraction = image.max(axis=(-2, -1))
    if np.any(fraction <= 0.0) or np.any(fraction > 1.0):
        raise ValueError("intensity must have a maximum in (0, 1] per image (normalised to sum 1 over the plane)")
    return fraction
