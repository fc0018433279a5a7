"""Spacing of a spot pair and its statistics: the measured spacing, its SD and RMSE against the truth, and
the Cramer-Rao bound on it.

Conventions: positions are ``(x, y)`` frame pixels (x = column, y = row), float64. A pair is ``front``
(index 0) and ``rear`` (index 1). Two spacings are reported:

- ``along``: ``(p_rear - p_front) . u`` with ``u`` the unit vector of the *true* front-to-rear direction
  (on the bench and in the simulated test ``u = +x``, so this is ``x_rear - x_front``);
- ``distance``: the 2-D distance ``|p_rear - p_front|``. Its error is the ``along`` error plus a term of
  order ``e_perp^2 / (2 s)`` (1e-5 px for errors of 0.03 px at 49 px): the two agree to that order.

The statistics of a sequence of ``n`` frames with spacing errors ``e_i = s_hat_i - s_i``:

- ``rmse_px = sqrt(mean(e_i^2))``: accuracy against the true per-frame spacing (includes any constant bias);
- ``sd_px = sqrt(sum((s_hat_i - mean(s_hat))^2) / (n - 1))``: the SD of the measured spacing itself, as a
  bench reports it without knowing the truth (the paper's "spacing SD"); where the true spacing varies
  from frame to frame (pointing drift moves it at the 1e-8 px level) that variation is part of it;
- ``error_sd_px``: the same sample SD of the errors ``e_i``; ``bias_px = mean(e_i)``.

The bound on the spacing of one frame is ``sqrt(u^T C_front u + u^T C_rear u)`` with ``C`` the CRLB
covariance of each spot's ``(x, y)`` (the two spots' noises are independent); a sequence reports its RMS
over the frames, ``sqrt(mean(sigma_i^2))``, the lowest RMSE an unbiased estimator can reach.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

__all__ = ["SpacingStats", "along_axis", "pair_spacing", "spacing_bound", "spacing_stats"]


def _pairs(name: str, value: Any) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (2, 2):
        raise ValueError(f"{name}: shape {arr.shape} must be (F, 2, 2): per frame (front, rear) x (x, y) px")
    return arr


def along_axis(truth_pairs: Any) -> np.ndarray:
    """``(F, 2)`` unit vectors of the true front-to-rear direction of each frame.

    Raises
    ------
    ValueError
        Naming ``truth_pairs`` where the two true positions coincide (no direction).
    """
    t = _pairs("truth_pairs", truth_pairs)
    d = t[:, 1] - t[:, 0]
    norm = np.hypot(d[:, 0], d[:, 1])
    if np.any(norm <= 0):
        raise ValueError(f"truth_pairs: frame {int(np.argmax(norm <= 0))} has coincident front and rear spots")
    return d / norm[:, None]


def pair_spacing(pairs: Any, axis: Any) -> tuple[np.ndarray, np.ndarray]:
    """Spacing of each frame's pair along ``axis`` and as a 2-D distance.

    Parameters
    ----------
    pairs : array_like
        ``(F, 2, 2)`` float64 per frame ``[front, rear]`` positions ``(x, y)`` in px.
    axis : array_like
        ``(F, 2)`` unit vectors (:func:`along_axis` of the truth) or ``(2,)`` for every frame.

    Returns
    -------
    along, distance : numpy.ndarray
        ``(F,)`` float64, px.
    """
    p = _pairs("pairs", pairs)
    u = np.broadcast_to(np.asarray(axis, dtype=np.float64), (p.shape[0], 2))
    d = p[:, 1] - p[:, 0]
    return np.einsum("fi,fi->f", d, u), np.hypot(d[:, 0], d[:, 1])


@dataclasses.dataclass(frozen=True)
class SpacingStats:
    """Statistics of one estimator's spacing over a sequence (module notes), px except ``n_frames``."""

    n_frames: int
    sd_px: float
    rmse_px: float
    bias_px: float
    error_sd_px: float
    mean_spacing_px: float
    max_abs_error_px: float

    def to_dict(self) -> dict[str, float | int]:
        return dataclasses.asdict(self)


def spacing_stats(measured: Any, true: Any) -> SpacingStats:
    """:class:`SpacingStats` of measured spacings against the true ones (``(F,)`` each, px, ``F >= 2``).

    Raises
    ------
    ValueError
        Naming ``measured`` or ``true`` for mismatched shapes, fewer than two frames or non-finite values.
    """
    m = np.asarray(measured, dtype=np.float64)
    t = np.asarray(true, dtype=np.float64)
    if m.ndim != 1 or m.shape != t.shape:
        raise ValueError(f"measured: shape {m.shape} must be (F,) and equal true's shape {t.shape}")
    if m.size < 2:
        raise ValueError(f"measured: {m.size} frames; the SD needs at least 2")
    for name, arr in (("measured", m), ("true", t)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: frame {int(np.argmax(~np.isfinite(arr)))} is not finite")
    err = m - t
    return SpacingStats(
        n_frames=int(m.size),
        sd_px=float(np.std(m, ddof=1)),
        rmse_px=float(math.sqrt(np.mean(err * err))),
        bias_px=float(np.mean(err)),
        error_sd_px=float(np.std(err, ddof=1)),
        mean_spacing_px=float(np.mean(m)),
        max_abs_error_px=float(np.max(np.abs(err))),
    )


def spacing_bound(cov_front: Any, cov_rear: Any, axis: Any) -> tuple[np.ndarray, float]:
    """Per-frame CRLB on the spacing along ``axis`` and its RMS over the frames.

    Parameters
    ----------
    cov_front, cov_rear : array_like
        ``(F, 2, 2)`` bound covariances of ``(x, y)`` of each spot, px^2.
    axis : array_like
        ``(F, 2)`` or ``(2,)`` unit vectors.

    Returns
    -------
    sigma : numpy.ndarray
        ``(F,)`` ``sqrt(u^T C_front u + u^T C_rear u)``, px.
    rms : float
        ``sqrt(mean(sigma^2))``, px.
    """
    cf = np.asarray(cov_front, dtype=np.float64)
    cr = np.asarray(cov_rear, dtype=np.float64)
    if cf.ndim != 3 or cf.shape[1:] != (2, 2) or cr.shape != cf.shape:
        raise ValueError(f"cov_front, cov_rear: shapes {cf.shape}, {cr.shape} must both be (F, 2, 2)")
    u = np.broadcast_to(np.asarray(axis, dtype=np.float64), (cf.shape[0], 2))
    var = np.einsum("fi,fij,fj->f", u, cf + cr, u)
    sigma = np.sqrt(var)
    return sigma, float(math.sqrt(np.mean(var)))
