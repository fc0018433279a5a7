"""Inputs of the robust network design, computed in float64 numpy before the network runs.

The robust design (``NetConfig(design="robust")``, the estimator ``net``) does not regress the bias of the
whole-window centre of gravity (paper eq. 6). For each window it computes:

- **a robust start** ``start_xy``: the adaptive-threshold centre of gravity (``atcog``: border median and
  ``1.4826 MAD`` of a 2-pixel border frame, threshold 3 sigma), whose scatter comes from the few pixels
  above the threshold rather than from the noise of all 1,024;
- **the tilt's shift** ``tilt_xy = p / pi (S5 cos phi, S5 sin phi)`` px: the tilt term ``S5 rho cos(t -
  phi)`` is a linear pupil phase, so it moves the spot rigidly (``p`` = pixels per lambda f/D of the
  training set); the network never sees the tilt, so an error in it cannot become a noisy target;
- **the window-frame aberration** of the other four terms, six numbers
  ``(S1, S2 cos phi, S2 sin phi, S3 cos 2 phi, S3 sin 2 phi, S4)`` in radians
  (:func:`simulator.optics.pupil.seidel_coefficients`): exact at every field azimuth ``phi``;
- **two level features**: ``log10(A)`` with ``A = max(peak - background, 1e-3)`` e- the spot's peak above
  the border median, and ``log10(max(sigma, 1e-3) / A)`` with ``sigma`` the border noise: the absolute signal
  and noise levels that a peak-normalised window hides;
- **the prepared window** ``(window - background) / A`` (float32: O(1) values, relative rounding 6e-8);
- with ``start_input`` (``NetConfig.start_input``), **two start features** ``(start_xy - c) / 4 px``, the
  start's offset from the window centre ``c``. The offset to learn is ``truth - start``: at low SNR the
  thresholded start scatters by several px with the few noise and signal pixels that pass the threshold,
  a non-linear function of the window that a network given only the window and the level cannot
  reconstruct, so without this input the start's scatter passes into the position almost unchanged
  (measured on the faint test spots: the error of the position followed that of the start with slope
  0.93-1.0). Given the start, the network can cancel it and locate the spot from the window itself.

The network predicts the offset ``truth + tilt_xy - start_xy`` and a per-axis log sigma; the position is
``start_xy + offset - tilt_xy`` in float64. ``targets`` builds the training labels the same way, so
training and inference share this one function.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from estimator.base import Flag
from estimator.classic import border_statistics, weighted_centroid
from estimator.net.model import N_ABERRATION, N_CONDITION_ROBUST, N_START, START_SCALE_PX, WINDOW_PX

__all__ = ["RobustInputs", "prepare", "tilt_shift_px"]

K_SIGMA = 3.0
"""Threshold of the robust start in border-noise sigmas (the ``atcog`` default)."""

BORDER_PX = 2
"""Border frame (px) of the background and noise estimates."""

FLOOR_E = 1e-3
"""Floor (e-) of the peak amplitude and border noise in the level features (avoids log of 0)."""


@dataclasses.dataclass(frozen=True)
class RobustInputs:
    """What :func:`prepare` computes for a batch of ``B`` windows.

    Attributes
    ----------
    windows : numpy.ndarray
        ``(B, 32, 32)`` float32 prepared windows.
    condition : numpy.ndarray
        ``(B, 8)`` float32: six window-frame aberration components (rad) and two level features; ``(B, 10)``
        with the two start features.
    start_xy : numpy.ndarray
        ``(B, 2)`` float64 robust start, window px.
    tilt_xy : numpy.ndarray
        ``(B, 2)`` float64 shift of the spot by the tilt, px.
    flags : numpy.ndarray
        ``(B,)`` uint8 flags of the start (``NO_SIGNAL`` where no pixel exceeds the threshold).
    """

    windows: np.ndarray
    condition: np.ndarray
    start_xy: np.ndarray
    tilt_xy: np.ndarray
    flags: np.ndarray


def tilt_shift_px(seidel: np.ndarray, azimuth_rad: np.ndarray, pixels_per_lambda_f_over_d: float) -> np.ndarray:
    """``(B, 2)`` float64 shift ``p / pi (S5 cos phi, S5 sin phi)`` px of spots with tilt ``S5`` at azimuth ``phi``."""
    s5 = np.asarray(seidel, dtype=np.float64)[:, 4]
    phi = np.asarray(azimuth_rad, dtype=np.float64)
    return (pixels_per_lambda_f_over_d / math.pi) * np.stack([s5 * np.cos(phi), s5 * np.sin(phi)], axis=1)


def start_features(start_xy: np.ndarray) -> np.ndarray:
    """``(B, 2)`` start features of window positions ``start_xy`` (px): their offset from the window centre
    in units of :data:`~estimator.net.model.START_SCALE_PX`."""
    return (np.asarray(start_xy, dtype=np.float64) - (WINDOW_PX - 1) / 2.0) / START_SCALE_PX


def prepare(windows: np.ndarray, priors: np.ndarray, azimuth_rad: np.ndarray,
            pixels_per_lambda_f_over_d: float, start_input: bool = False) -> RobustInputs:
    """The robust design's inputs (module notes) for validated float64 ``(B, 32, 32)`` windows in e-,
    ``(B, 5)`` field-frame Seidel priors (rad) and ``(B,)`` azimuths (rad); ``start_input`` appends the
    two start features (a network of ``NetConfig(start_input=True)``)."""
    from simulator.optics.pupil import seidel_coefficients

    w = np.asarray(windows, dtype=np.float64)
    if w.ndim != 3 or w.shape[1:] != (WINDOW_PX, WINDOW_PX):
        raise ValueError(f"windows: shape {w.shape} must be (B, {WINDOW_PX}, {WINDOW_PX})")
    background, sigma = border_statistics(w, BORDER_PX)
    start, flags = weighted_centroid(np.maximum(w - (background + K_SIGMA * sigma)[:, None, None], 0.0))
    amplitude = np.maximum(w.max(axis=(1, 2)) - background, FLOOR_E)
    level = np.stack([np.log10(amplitude), np.log10(np.maximum(sigma, FLOOR_E) / amplitude)], axis=1)
    frame = seidel_coefficients(np.asarray(priors, dtype=np.float64), np.asarray(azimuth_rad, dtype=np.float64))
    parts = [frame[:, :N_ABERRATION], level]
    if start_input:
        parts.append(start_features(start))
    condition = np.concatenate(parts, axis=1)
    assert condition.shape[1] == N_CONDITION_ROBUST + (N_START if start_input else 0)
    prepared = (w - background[:, None, None]) / amplitude[:, None, None]
    flags = np.where(flags & int(Flag.NO_SIGNAL), np.uint8(Flag.NO_SIGNAL), np.uint8(0)).astype(np.uint8)
    return RobustInputs(
        windows=prepared.astype(np.float32),
        condition=condition.astype(np.float32),
        start_xy=start,
        tilt_xy=tilt_shift_px(priors, azimuth_rad, pixels_per_lambda_f_over_d),
        flags=flags,
    )
