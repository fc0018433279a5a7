"""The detector stages on a whole frame: :class:`simulator.detector.DetectorNoise`, frame-aware shot noise.

The stages and their fixed order are those of :class:`~simulator.detector.DetectorNoise`
(``background -> shot -> full_well -> read -> gain -> adc``, only the declared ones). Every stage runs
as that class defines it, except that the shot stage draws the frame's many identical background pixels
by inversion (:func:`simulator.render.shot.frame_shot_noise`, exact Poisson, about 4x faster on a
2048 x 2048 frame). Without a shot stage the result is bit-identical to ``DetectorNoise.__call__``.

With a shot stage (and a background level the inversion table covers) the stages run fused
(:func:`_fused`): the same draws in the same order and the same float64 operations on every pixel, so the
same bytes as running the stages one by one (:func:`staged_detector`, the reference a test compares it
with), but without a frame-sized pass for the background (the flat pixels' counts come from the level
alone; only the lit pixels add it), without the full-well pass on flat pixels whose counts cannot reach
it, with the flat counts held in float32 (exact integers) until read noise is added, in place, and
without re-validating values that are finite by construction.
"""
from __future__ import annotations

import numpy as np

from ..detector import DetectorNoise, ShotNoise
from .shot import MAX_TABLE_LEVEL, flat_max_count, flat_poisson, frame_shot_noise

__all__ = ["apply_detector", "staged_detector"]


def staged_detector(noise: DetectorNoise, expected_e: np.ndarray, lit: np.ndarray,
                    rng: np.random.Generator) -> np.ndarray:
    """The declared stages one by one (each as ``DetectorNoise`` defines it, shot noise by
    :func:`~simulator.render.shot.frame_shot_noise`), as float32: :func:`apply_detector`'s reference."""
    level = noise.background.level_e if noise.background is not None else 0.0
    values = expected_e
    for stage in noise.stages:
        if isinstance(stage, ShotNoise):
            values = frame_shot_noise(values, lit, level, rng)
        else:
            values = stage(values, rng)
    return values.astype(np.float32)


def _fused(noise: DetectorNoise, expected_e: np.ndarray, lit: np.ndarray, level: float,
           rng: np.random.Generator) -> np.ndarray:
    """:func:`staged_detector` for a pipeline with a shot stage and ``level <= MAX_TABLE_LEVEL``, fused.

    Stages before shot can only be the background; after it come full_well, read, gain, adc in that
    order. Every operation below is the one its stage performs (IEEE addition and multiplication are
    commutative, so ``z * sigma + counts`` is bit for bit ``counts + sigma * z``).
    """
    shape = expected_e.shape
    where = np.flatnonzero(lit)
    lam = expected_e.ravel()[where]
    if noise.background is not None:
        lam = lam + level
    flat = flat_poisson(level, expected_e.size, rng, dtype=np.float32)  # draw order: frame_shot_noise's
    spots = rng.poisson(lam).astype(np.float64)
    if noise.full_well is not None:
        spots = np.minimum(spots, noise.full_well.capacity_e)  # flat counts are below it (checked by caller)
    if noise.read is not None:
        values = rng.standard_normal(shape)
        spot_z = values.ravel()[where]
        np.multiply(values, noise.read.sigma_e, out=values)
        np.add(values, flat.reshape(shape), out=values)
        values.ravel()[where] = spots + noise.read.sigma_e * spot_z
    else:
        values = flat.reshape(shape).astype(np.float64)
        values.ravel()[where] = spots
    if noise.gain is not None:
        np.divide(values, noise.gain.e_per_adu, out=values)
        np.add(values, noise.gain.offset_adu, out=values)
    if noise.adc is not None:
        np.rint(values, out=values)
        np.clip(values, 0.0, float(2**noise.adc.bits - 1), out=values)
    return values.astype(np.float32)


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
    if (noise.shot is not None and level <= MAX_TABLE_LEVEL
            and (noise.full_well is None or flat_max_count(level) <= noise.full_well.capacity_e)):
        return _fused(noise, expected_e, lit, level, rng)
    return staged_detector(noise, expected_e, lit, rng)
