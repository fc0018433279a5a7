"""Robust background level and pixel noise of a frame: median and MAD of a regular subsample."""
from __future__ import annotations

import numpy as np

__all__ = ["MAD_TO_SIGMA", "check_frame", "estimate_background", "median_mad"]

#: ``sigma = 1.4826 * MAD`` for Gaussian noise.
MAD_TO_SIGMA = 1.482602218505602


def check_frame(frame, finite: bool = True) -> np.ndarray:
    """Return ``frame`` as a 2-D real array (not copied when it already is one).

    ``finite=False`` skips the scan for NaN and infinite pixels (for callers that check what they use).

    Raises
    ------
    ValueError
        Naming ``frame`` when it is not 2-D, not real, empty, or holds NaN or infinite pixels.
    """
    array = np.asarray(frame)
    if array.ndim != 2 or array.shape[0] < 1 or array.shape[1] < 1:
        raise ValueError(f"frame must be a non-empty 2-D image indexed [row, col]; got shape {array.shape}")
    if not (np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)):
        raise ValueError(f"frame must hold real numbers; got dtype {array.dtype}")
    # One float64 sum propagates any NaN or inf; the elementwise scan runs only to report the culprit.
    if finite and np.issubdtype(array.dtype, np.floating) and not np.isfinite(np.sum(array, dtype=np.float64)):
        bad = ~np.isfinite(array)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            raise ValueError(
                f"frame must be finite (allowed: any finite real); {int(bad.sum())} pixel(s) are NaN or "
                f"infinite, the first at (x={int(col)}, y={int(row)}) = {array[row, col]!r}"
            )
    return array


def estimate_background(frame, stride: int = 8) -> tuple[float, float]:
    """Background level and pixel-noise sigma of a frame, robust to the few pixels the spots cover.

    Parameters
    ----------
    frame : array_like, shape (H, W)
        Image indexed ``[row, col]``, in any unit (ADU or e-); finite.
    stride : int
        Every ``stride``-th pixel along each axis is sampled, >= 1.

    Returns
    -------
    (level, sigma) : float, float
        Median of the samples and ``1.4826 * MAD``, in the frame's unit (float64). On quantised frames
        the MAD is a multiple of half a code; ``sigma`` is 0 for a constant frame.
    """
    array = check_frame(frame)
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise ValueError(f"stride must be an integer >= 1; got {stride!r}")
    return median_mad(array, int(stride))


def median_mad(array: np.ndarray, stride: int) -> tuple[float, float]:
    """``(median, 1.4826 MAD)`` of ``array[::stride, ::stride]`` for an already checked frame."""
    samples = np.asarray(array[::stride, ::stride], dtype=np.float64).ravel()
    level = float(np.median(samples))
    sigma = MAD_TO_SIGMA * float(np.median(np.abs(samples - level)))
    return level, sigma
