"""SExtractor-style iterative windowed centroid (``XWIN_IMAGE`` / ``YWIN_IMAGE``)."""
from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import numpy as np

from estimator.base import Estimate, Estimator, Flag, register, validate_inputs
from estimator.classic import AdaptiveThresholdCoG, border_statistics
from simulator import validate

__all__ = ["WindowedCentroid", "half_light_radius"]

FWHM_PER_SIGMA = 2.0 * np.sqrt(2.0 * np.log(2.0))


def half_light_radius(signal: np.ndarray, centre_xy: np.ndarray) -> np.ndarray:
    """Radius (px) about ``centre_xy`` that holds half of each window's total background-subtracted flux.

    Parameters
    ----------
    signal : numpy.ndarray
        ``(B, H, W)`` float64 background-subtracted pixel values (may be negative).
    centre_xy : numpy.ndarray
        ``(B, 2)`` window-pixel ``(x, y)`` of the centre.

    Returns
    -------
    numpy.ndarray
        ``(B,)`` radius in pixels, linearly interpolated on the growth curve of pixel-centre distances
        (first crossing of half the total); 0 where the total flux is not positive.
    """
    b, h, w = signal.shape
    yy, xx = np.mgrid[0:h, 0:w]
    r = np.hypot(xx.ravel()[None, :] - centre_xy[:, :1], yy.ravel()[None, :] - centre_xy[:, 1:])
    order = np.argsort(r, axis=1, kind="stable")
    r_sorted = np.take_along_axis(r, order, axis=1)
    cum = np.cumsum(np.take_along_axis(signal.reshape(b, -1), order, axis=1), axis=1)
    half = 0.5 * cum[:, -1]
    k = np.argmax(cum >= half[:, None], axis=1)
    rows = np.arange(b)
    c_hi, r_hi = cum[rows, k], r_sorted[rows, k]
    c_lo = np.where(k > 0, cum[rows, np.maximum(k - 1, 0)], 0.0)
    r_lo = np.where(k > 0, r_sorted[rows, np.maximum(k - 1, 0)], 0.0)
    span = c_hi - c_lo
    frac = np.where(span > 0, (half - c_lo) / np.where(span > 0, span, 1.0), 1.0)
    radius = r_lo + np.clip(frac, 0.0, 1.0) * (r_hi - r_lo)
    return np.where(half > 0, radius, 0.0)


@register("windowed")
@dataclasses.dataclass(frozen=True)
class WindowedCentroid(Estimator):
    """Iterative Gaussian-windowed centroid, SExtractor's ``XWIN`` / ``YWIN``.

    Rule: subtract the border-median background ``bkg`` (no clipping), start at the adaptive-threshold
    CoG ``c_0``, take the Gaussian window ``w_i = exp(-|x_i - c_k|^2 / (2 s_win^2))`` with
    ``s_win = 2 r_50 / 2.3548`` (a window whose FWHM is the half-light diameter; ``r_50`` measured
    about ``c_0``, clamped to ``[min_sigma_px, min(H, W) / 2]``), and iterate::

        c_{k+1} = c_k + 2 * sum_i w_i S_i (x_i - c_k) / sum_i w_i S_i

    The factor 2 is SExtractor's correction: for a Gaussian spot of the window's own width, the raw
    weighted offset is half the true offset, so doubling it makes the step exact. Iteration stops when
    the step is below ``tol_px`` (SExtractor: 2e-4 px) or after ``max_iter`` steps (flag
    ``NOT_CONVERGED``). Weights are evaluated at pixel centres (no sub-pixel sampling of the window).
    A non-positive weighted flux or an iterate outside the window falls back to ``c_0`` (``FALLBACK``).

    Parameters
    ----------
    tol_px : float
        Step length in pixels below which the iteration stops (default 2e-4).
    max_iter : int
        Iteration limit (default 16, as SExtractor).
    min_sigma_px : float
        Lower bound of the window sigma in pixels (default 0.5).
    border : int
        Border width in pixels for the background median (default 2).
    """

    needs: ClassVar[frozenset[str]] = frozenset()  # the windows alone

    tol_px: float = 2e-4
    max_iter: int = 16
    min_sigma_px: float = 0.5
    border: int = 2

    def __post_init__(self) -> None:
        validate.number("tol_px", self.tol_px, 0.0, low_open=True)
        validate.number("min_sigma_px", self.min_sigma_px, 0.0, low_open=True)
        validate.integer("max_iter", self.max_iter, 1)

    def _estimate_local(self, windows: np.ndarray, priors: np.ndarray | None) -> Estimate:
        return self._fit_all(windows)[0]

    def fit(self, windows: Any) -> tuple[Estimate, np.ndarray]:
        """Centroid ``(B, H, W)`` windows (any real dtype; checked as by :meth:`estimate`): the window-pixel
        :class:`~estimator.base.Estimate` (no origins) and the Gaussian window's sigma ``s_win`` ``(B,)`` px
        that each iteration used."""
        return self._fit_all(validate_inputs(windows)[0])

    def _fit_all(self, windows: np.ndarray) -> tuple[Estimate, np.ndarray]:
        b, h, w = windows.shape
        start = AdaptiveThresholdCoG(border=self.border)._estimate_local(windows, None)
        bkg, _ = border_statistics(windows, self.border)
        signal = windows - bkg[:, None, None]
        r50 = half_light_radius(signal, start.xy)
        sigma_win = np.clip(2.0 * r50 / FWHM_PER_SIGMA, self.min_sigma_px, min(h, w) / 2.0)

        xs = np.arange(w, dtype=np.float64)
        ys = np.arange(h, dtype=np.float64)
        xy = start.xy.copy()
        flags = start.flags.copy()
        active = flags == Flag.OK
        failed = np.zeros(b, dtype=bool)
        converged = ~active
        inv2s2 = 0.5 / sigma_win**2
        for _ in range(self.max_iter):
            if not active.any():
                break
            idx = np.flatnonzero(active)
            dx = xs[None, :] - xy[idx, :1]
            dy = ys[None, :] - xy[idx, 1:]
            wx = np.exp(-dx**2 * inv2s2[idx, None])
            wy = np.exp(-dy**2 * inv2s2[idx, None])
            s_wx = np.einsum("bhw,bw->bh", signal[idx], wx)
            s_dxwx = np.einsum("bhw,bw->bh", signal[idx], wx * dx)
            flux = np.einsum("bh,bh->b", s_wx, wy)
            mx = np.einsum("bh,bh->b", s_dxwx, wy)
            my = np.einsum("bh,bh->b", s_wx, wy * dy)
            good = flux > 0
            step = 2.0 * np.stack([mx, my], axis=1) / np.where(good, flux, 1.0)[:, None]
            new = xy[idx] + step
            inside = (new[:, 0] >= -0.5) & (new[:, 0] <= w - 0.5) & (new[:, 1] >= -0.5) & (new[:, 1] <= h - 0.5)
            ok = good & inside & np.isfinite(new).all(axis=1)
            xy[idx[ok]] = new[ok]
            failed[idx[~ok]] = True
            done = ok & (np.hypot(step[:, 0], step[:, 1]) < self.tol_px)
            converged[idx[done]] = True
            active[idx[~ok | done]] = False
        xy[failed] = start.xy[failed]
        flags[failed] |= np.uint8(Flag.FALLBACK)
        flags[active & ~converged] |= np.uint8(Flag.NOT_CONVERGED)
        return Estimate(xy, None, flags), sigma_win
