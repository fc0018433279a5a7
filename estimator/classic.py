"""The centre-of-gravity family: plain, thresholded, adaptive-threshold and intensity-weighted CoG.

All four are first moments ``x = sum(w x_i) / sum(w)`` of a per-pixel weight ``w`` derived from the pixel
values; they differ only in the weight rule, stated in each class. Sums are float64 over window pixel
coordinates (x = column index, y = row index, pixel centres at integers). A window with no positive
total weight, or a constant window, returns the window centre with :attr:`~estimator.base.Flag.NO_SIGNAL`.
Everything is vectorized over the batch.
"""
from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from estimator.base import Estimate, Estimator, Flag, register, window_centre
from simulator import validate

__all__ = [
    "AdaptiveThresholdCoG",
    "CenterOfGravity",
    "IntensityWeightedCoG",
    "ThresholdedCoG",
    "border_statistics",
    "flat_flags",
    "weighted_centroid",
]

MAD_TO_SIGMA = 1.482602218505602
"""``1 / Phi^-1(3/4)``: the median absolute deviation of a normal sample times this is its sigma."""


def weighted_centroid(weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First moment of non-negative-total weights over window pixel coordinates.

    Parameters
    ----------
    weights : numpy.ndarray
        ``(B, H, W)`` float64 weights.

    Returns
    -------
    xy : numpy.ndarray
        ``(B, 2)`` window-pixel ``(x, y)``; the window centre where the total weight is not positive.
    flags : numpy.ndarray
        ``(B,)`` uint8, :attr:`Flag.NO_SIGNAL` where the total weight is not positive (or is so small
        against the weights' magnitude that the ratio is meaningless: below 1e-12 of ``sum |w|``).
    """
    b, h, w = weights.shape
    row_sums = weights.sum(axis=2)
    col_sums = weights.sum(axis=1)
    total = col_sums.sum(axis=1)
    scale = np.abs(weights).sum(axis=(1, 2))
    ok = (total > 1e-12 * scale) & (total > 0.0)
    safe = np.where(ok, total, 1.0)
    x = col_sums @ np.arange(w, dtype=np.float64) / safe
    y = row_sums @ np.arange(h, dtype=np.float64) / safe
    xy = np.stack([x, y], axis=1)
    xy[~ok] = window_centre(weights.shape)
    flags = np.where(ok, Flag.OK, Flag.NO_SIGNAL).astype(np.uint8)
    return xy, flags


def flat_flags(windows: np.ndarray) -> np.ndarray:
    """``(B,)`` uint8 :attr:`Flag.NO_SIGNAL` where a window is constant (every pixel equal: no spot to find).

    A rule whose weights stay positive on such a window (the plain CoG, a peak-fraction threshold) would
    return the window centre unflagged; the centre is what it returns, now with the flag.
    """
    flat = windows.max(axis=(1, 2)) == windows.min(axis=(1, 2))
    return np.where(flat, Flag.NO_SIGNAL, Flag.OK).astype(np.uint8)


def _flat_at_centre(windows: np.ndarray, xy: np.ndarray, flags: np.ndarray) -> Estimate:
    """The estimate with constant windows set to ``NO_SIGNAL`` at the exact window centre (the moments of
    a constant window give it only up to rounding)."""
    flat = flat_flags(windows)
    xy[flat != 0] = window_centre(windows.shape)
    return Estimate(xy, None, flags | flat)


def border_statistics(windows: np.ndarray, border: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Background level and noise of each window from its border pixels.

    Parameters
    ----------
    windows : numpy.ndarray
        ``(B, H, W)`` float64.
    border : int
        Width in pixels of the frame of border pixels used (``1 <= border``, ``2 border < min(H, W)``).

    Returns
    -------
    background : numpy.ndarray
        ``(B,)`` median of the border pixels.
    sigma : numpy.ndarray
        ``(B,)`` ``1.4826 * MAD`` of the border pixels (the standard deviation for Gaussian noise).
    """
    b, h, w = windows.shape
    validate.integer("border", border, 1)
    if 2 * border >= min(h, w):
        side = 2 * border + 1
        raise ValueError(f"windows: {h} x {w} px is too small for this estimator, which measures the background on a "
                         f"{border} px border frame: windows need at least {side} x {side} px")
    mask = np.ones((h, w), dtype=bool)
    mask[border:-border, border:-border] = False
    edge = windows[:, mask]
    background = np.median(edge, axis=1)
    sigma = MAD_TO_SIGMA * np.median(np.abs(edge - background[:, None]), axis=1)
    return background, sigma


@register("cog")
@dataclasses.dataclass(frozen=True)
class CenterOfGravity(Estimator):
    """Plain centre of gravity (paper eq. 3): ``w = I``, the first moment of the raw window.

    ``x = sum_ij I_ij j / sum_ij I_ij``, ``y = sum_ij I_ij i / sum_ij I_ij`` over every pixel of the
    window, with no threshold and no background removal, so a flat background pulls the answer towards
    the window centre. Unbiased for a symmetric spot wholly inside the window on zero background; with
    a pixel-integrated Gaussian of sigma s the pixelation error is of order ``exp(-2 pi^2 s^2)`` px.
    """

    needs: ClassVar[frozenset[str]] = frozenset()  # the windows alone

    def _estimate_local(self, windows: np.ndarray, priors: np.ndarray | None) -> Estimate:
        xy, flags = weighted_centroid(windows)
        return _flat_at_centre(windows, xy, flags)


@register("tcog")
@dataclasses.dataclass(frozen=True)
class ThresholdedCoG(Estimator):
    """Thresholded centre of gravity with a fixed rule: ``w = max(I - T, 0)``.

    ``T = fraction * max(I)`` per window (the peak fraction rule), or ``T = threshold`` when an absolute
    level (same units as the pixels, e.g. photo-electrons) is given. Removes a flat background up to
    ``T`` and the noise below it; the threshold is not adapted to the window's own statistics.

    Parameters
    ----------
    fraction : float
        Fraction of the window peak used as threshold, ``0 <= fraction < 1`` (default 0.1).
    threshold : float or None
        Absolute threshold in pixel units; when given it replaces the peak fraction rule.
    """

    needs: ClassVar[frozenset[str]] = frozenset()  # the windows alone

    fraction: float = 0.1
    threshold: float | None = None

    def __post_init__(self) -> None:
        validate.number("fraction", self.fraction, 0.0, 1.0, high_open=True)
        if self.threshold is not None:
            validate.number("threshold", self.threshold)

    def _estimate_local(self, windows: np.ndarray, priors: np.ndarray | None) -> Estimate:
        if self.threshold is None:
            t = self.fraction * windows.max(axis=(1, 2))
        else:
            t = np.full(windows.shape[0], float(self.threshold))
        xy, flags = weighted_centroid(np.maximum(windows - t[:, None, None], 0.0))
        return _flat_at_centre(windows, xy, flags)


@register("atcog")
@dataclasses.dataclass(frozen=True)
class AdaptiveThresholdCoG(Estimator):
    """Adaptive-threshold centre of gravity: ``w = max(I - T, 0)`` with ``T = bkg + k sigma`` per window.

    ``bkg`` is the median of the window's border pixels (a frame ``border`` pixels wide) and ``sigma``
    is ``1.4826 * MAD`` of the same pixels, so the threshold follows each window's own background and
    noise. With a noiseless border ``sigma = 0`` and the rule reduces to background subtraction.

    Parameters
    ----------
    k_sigma : float
        Threshold in noise standard deviations above the background, ``k_sigma >= 0`` (default 3).
    border : int
        Width of the border frame in pixels (default 2).
    """

    needs: ClassVar[frozenset[str]] = frozenset()  # the windows alone

    k_sigma: float = 3.0
    border: int = 2

    def __post_init__(self) -> None:
        validate.number("k_sigma", self.k_sigma, 0.0)
        validate.integer("border", self.border, 1)

    def _estimate_local(self, windows: np.ndarray, priors: np.ndarray | None) -> Estimate:
        bkg, sigma = border_statistics(windows, self.border)
        t = bkg + self.k_sigma * sigma
        xy, flags = weighted_centroid(np.maximum(windows - t[:, None, None], 0.0))
        return Estimate(xy, None, flags)


@register("iwcog")
@dataclasses.dataclass(frozen=True)
class IntensityWeightedCoG(Estimator):
    """Intensity-weighted centre of gravity: ``w = max(I - bkg, 0) ** power``.

    ``bkg`` is the median of the border pixels (a frame ``border`` pixels wide). Raising the
    background-subtracted intensity to ``power`` (2 by default) weights the core of the spot over its
    wings and over the residual noise. The intensity is divided by its per-window maximum before the
    power, which leaves the centroid unchanged and keeps ``I ** power`` in range for any photon count.

    Parameters
    ----------
    power : float
        Exponent ``p > 0`` of the weights (default 2).
    border : int
        Width of the border frame in pixels (default 2).
    """

    needs: ClassVar[frozenset[str]] = frozenset()  # the windows alone

    power: float = 2.0
    border: int = 2

    def __post_init__(self) -> None:
        validate.number("power", self.power, 0.0, low_open=True)
        validate.integer("border", self.border, 1)

    def _estimate_local(self, windows: np.ndarray, priors: np.ndarray | None) -> Estimate:
        bkg, _ = border_statistics(windows, self.border)
        signal = np.maximum(windows - bkg[:, None, None], 0.0)
        peak = signal.max(axis=(1, 2))
        signal /= np.where(peak > 0, peak, 1.0)[:, None, None]
        xy, flags = weighted_centroid(signal**self.power)
        return Estimate(xy, None, flags)
