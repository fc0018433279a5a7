"""The detector stages on a whole frame: :class:`simulator.detector.DetectorNoise`, frame-aware shot noise.

The stages and their fixed order are those of :class:`~simulator.detector.DetectorNoise`
(``background -> shot -> full_well -> read -> gain -> adc``, only the declared ones). Every stage runs
as that class defines it, except that the shot stage draws the frame's many identical background pixels
by inversion (:func:`simulator.render.shot.frame_shot_noise`, exact Poisson, about 4x faster on a
2048 x 2048 frame). Without a shot stage the result is bit-identical to ``DetectorNoise.__call__``.
"""
from __future__ import annotations

import numpy as np

from ..detector import DetectorNoise, ShotNoise
from .shot import frame_shot_noise

__all__ = ["apply_detector"]


def apply_detector(noise: DetectorNoise, expected_e: np.ndarray, lit: np.ndarray,
                   rng: np.random.Generator) -> np.ndarray:
    """One noisy realisation of an expected frame, as float32.

    Parameters
    ----------
    noise : DetectorNoise
        The declared stages.
    expected_e : numpy.ndarray, (H, W) float64
        Expected signal photo-electrons per pixel before the background stage, ``[row, col]``; exactly 0
        outside ``lit``.
    lit : numpy.ndarray, (H, W) bool
        Pixels covered by spot windows (from :func:`simulator.render.placement.place_windows`).
    rng : numpy.random.Generator
        The frame's detector stream; stages draw in their fixed order, each filling the frame in C order.

    Returns
    -------
    numpy.ndarray, (H, W) float32
        Pixel values in ``noise.unit`` (e- without a gain stage, ADU with one). All stages compute in
        float64; the final float32 cast is exact for counts and ADC codes up to 2**24 and otherwise
        rounds by 6e-8 relative, far below the shot noise.
    """
    if expected_e.ndim != 2 or expected_e.shape != lit.shape:
        raise ValueError(f"expected_e {expected_e.shape} and lit {lit.shape} must be the same (H, W) shape")
    spots = expected_e[lit]
    if not (np.all(np.isfinite(spots)) and np.all(spots >= 0.0)):
        raise ValueError("expected_e must be finite and >= 0 on the lit pixels")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    level = noise.background.level_e if noise.background is not None else 0.0
    values = expected_e
    for stage in noise.stages:
        if isinstance(stage, ShotNoise):
            values = frame_shot_noise(values, lit, level, rng)
        else:
            values = stage(values, rng)
    return values.astype(np.float32)
