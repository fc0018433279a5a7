"""Estimator windows cut from a frame around coarse spot centres, with their integer origins.

A window's origin is the frame ``(x, y)`` of its pixel ``[0, 0]``: frame pixel ``(x, y)`` is window
pixel ``[y - oy, x - ox]``, so a window-local position plus the origin is the frame position, exactly
(integer origins make the addition exact up to the float64 rounding of one sum).
"""
from __future__ import annotations

import numpy as np

from .background import check_frame

__all__ = ["window_origins", "cut_windows"]


def _check_window(window, shape: tuple[int, int]) -> int:
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
        raise ValueError(f"window must be an integer >= 1 px; got {window!r}")
    if window > min(shape):
        raise ValueError(f"window of {window} px does not fit in the frame of shape {shape} (rows, cols)")
    return int(window)


def _check_centres(centres) -> np.ndarray:
    arr = np.asarray(centres, dtype=np.float64)
    if arr.ndim == 1 and arr.shape == (2,):
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"centres must have shape (B, 2) of frame (x, y) px; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("centres must be finite frame (x, y) px; got NaN or infinite values")
    return arr


def window_origins(centres, window: int, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Integer window origins that centre each coarse position and keep the window inside the frame.

    Parameters
    ----------
    centres : array_like, shape (B, 2)
        Coarse centres ``(x, y)`` in frame px (x = column, y = row, pixel centres at integers).
    window : int
        Window side in px, at most the frame's smaller side.
    shape : (int, int)
        Frame shape ``(rows, cols)``.

    Returns
    -------
    origins : numpy.ndarray, int64, shape (B, 2)
        ``(ox, oy) = floor(c - (window - 1) / 2 + 1/2)``, the centre then lies within half a pixel of the
        window centre ``(window - 1) / 2``; clipped to ``[0, cols - window] x [0, rows - window]``.
    clipped : numpy.ndarray, bool, shape (B,)
        True where the centred window would have left the frame and was shifted inside (the centre is
        then off the window centre by the shift).
    """
    c = _check_centres(centres)
    rows, cols = int(shape[0]), int(shape[1])
    w = _check_window(window, (rows, cols))
    ideal = np.floor(c - 0.5 * (w - 1) + 0.5).astype(np.int64)
    high = np.array([cols - w, rows - w], dtype=np.int64)
    origins = np.clip(ideal, 0, high)
    clipped = np.any(origins != ideal, axis=1)
    return origins, clipped


def cut_windows(frame, centres, window: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """Cut ``window x window`` float64 copies of ``frame`` around ``centres``.

    Parameters
    ----------
    frame : array_like, shape (H, W)
        Image indexed ``[row, col]``; finite inside the windows (only those pixels are checked).
    centres : array_like, shape (B, 2)
        Coarse centres ``(x, y)`` in frame px.
    window : int
        Window side in px (32 for the estimators), at most ``min(H, W)``.

    Returns
    -------
    windows : numpy.ndarray, float64, shape (B, window, window)
        Copies indexed ``[spot, row, col]``; always fully inside the frame.
    origins : numpy.ndarray, int64, shape (B, 2)
        Frame ``(x, y)`` of each window's pixel ``[0, 0]`` (see :func:`window_origins`, which also says
        which windows were shifted at the frame edge).
    """
    array = check_frame(frame, finite=False)
    origins, _ = window_origins(centres, window, array.shape)
    w = int(window)
    out = np.empty((origins.shape[0], w, w), dtype=np.float64)
    for k, (ox, oy) in enumerate(origins):
        out[k] = array[oy:oy + w, ox:ox + w]
    # Only the cut pixels matter: check them rather than the whole frame.
    bad = ~np.isfinite(out)
    if bad.any():
        k, row, col = np.argwhere(bad)[0]
        raise ValueError(f"frame must be finite (allowed: any finite real) inside the windows; window {int(k)} "
                         f"has NaN or inf at frame (x={int(origins[k, 0] + col)}, y={int(origins[k, 1] + row)})")
    return out, origins
