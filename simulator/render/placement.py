"""Placing spot windows into a frame: integer origins, sub-pixel centres, clipping at the detector edge.

A spot whose paraxial point is ``(x, y)`` (frame px, float64; x = column, y = row, pixel centres at
integers) gets a ``W x W`` window whose pixel ``[0, 0]`` lies at the integer frame pixel
``origin = round((x, y) - (W - 1) / 2)``; the spot model renders it with the centre
``(x, y) - origin`` in window px, within half a pixel of the window's middle ``(W - 1) / 2``. All the
sub-pixel accuracy lives in that centre: the placement itself only adds whole pixels, so it neither
loses nor doubles light. A window that reaches past the detector keeps only its on-detector pixels
(that light falls beside the sensor); overlapping windows add.
"""
from __future__ import annotations

import numpy as np

__all__ = ["window_origins", "place_windows"]


def window_origins(positions_px: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Integer origins and in-window centres of windows around ``positions_px``.

    Parameters
    ----------
    positions_px : array_like, (B, 2) float64
        Paraxial points ``(x, y)`` in frame px.
    window : int
        Window size W in px.

    Returns
    -------
    origins : numpy.ndarray, (B, 2) int64
        Frame pixel ``(x0, y0)`` of each window's pixel ``[0, 0]``.
    centres : numpy.ndarray, (B, 2) float64
        ``positions_px - origins``, the centres to hand to the spot model (window px), each in
        ``[(W - 1) / 2 - 1/2, (W - 1) / 2 + 1/2]``.
    """
    xy = np.asarray(positions_px, dtype=np.float64).reshape(-1, 2)
    if not np.all(np.isfinite(xy)):
        raise ValueError("positions_px must be finite frame pixel coordinates")
    half = 0.5 * (window - 1)
    origins = np.floor(xy - half + 0.5).astype(np.int64)
    return origins, xy - origins


def place_windows(frame: np.ndarray, windows: np.ndarray, origins: np.ndarray,
                  scale: np.ndarray) -> np.ndarray:
    """Add ``scale[b] * windows[b]`` into ``frame`` at ``origins[b]``, in place; return the lit-pixel mask.

    Parameters
    ----------
    frame : numpy.ndarray, (H, W) float64
        Expected photo-electrons per pixel, ``[row, col]``; modified in place.
    windows : numpy.ndarray, (B, w, w) float64
        Pixel-integrated intensities (each sums to its energy fraction).
    origins : numpy.ndarray, (B, 2) int
        Frame pixel ``(x0, y0)`` of each window's pixel ``[0, 0]``.
    scale : numpy.ndarray, (B,) float64
        Photo-electrons of each whole spot.

    Returns
    -------
    numpy.ndarray, (H, W) bool
        True on every frame pixel that some window covers (on the detector); elsewhere the frame is
        left exactly as it was.
    """
    rows, cols = frame.shape
    size = windows.shape[-1]
    lit = np.zeros(frame.shape, dtype=bool)
    for window, (x0, y0), s in zip(windows, np.asarray(origins), np.asarray(scale, dtype=np.float64)):
        c0, c1 = max(int(x0), 0), min(int(x0) + size, cols)
        r0, r1 = max(int(y0), 0), min(int(y0) + size, rows)
        if c0 >= c1 or r0 >= r1:
            continue
        frame[r0:r1, c0:c1] += s * window[r0 - y0:r1 - y0, c0 - x0:c1 - x0]
        lit[r0:r1, c0:c1] = True
    return lit
