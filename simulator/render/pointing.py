"""Per-frame pointing of the bench: beam jitter and drift, wedge or receiver vibration.

A frame at time ``t = i / frame_rate_hz`` gets three small tilts, each ``(x, y)`` in radians as
:func:`simulator.geometry.trace` takes them (``x`` in the plane of incidence, moving spots towards the
detector's ``+x``; ``y`` out of it, towards ``+y``):

- ``beam_tilt_rad`` from ``[jitter]``: ``drift * t + sigma * N(0, 1)`` per axis (x first, then y). It
  tilts the incoming beam, so both spots move together by about ``f tilt / pitch`` px and their spacing
  changes only at second order.
- ``wedge_tilt_rad`` or ``receiver_tilt_rad`` from ``[vibration]`` (its ``target``): ``"sinusoid"``
  gives ``amplitude * sin(2 pi f t + phase)`` per axis (no randomness), ``"gaussian"`` gives
  ``sigma * N(0, 1)`` per axis (x first, then y).

Each effect draws from its own stream, so declaring one never changes the draws of another.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..scene import Scene
from ..scene.effects import GaussianVibration, SinusoidVibration

__all__ = ["FrameTilts", "draw_tilts"]

_URAD = 1e-6


@dataclass(frozen=True)
class FrameTilts:
    """The tilts of one frame, each ``(x, y)`` in radians (float64); all zero when nothing is declared."""

    beam_tilt_rad: tuple[float, float] = (0.0, 0.0)
    wedge_tilt_rad: tuple[float, float] = (0.0, 0.0)
    receiver_tilt_rad: tuple[float, float] = (0.0, 0.0)


def _jitter(scene: Scene, t: float, rng: np.random.Generator) -> tuple[float, float]:
    j = scene.jitter
    z = rng.standard_normal(2)
    return ((j.drift_x_urad_per_s * t + j.sigma_x_urad * z[0]) * _URAD,
            (j.drift_y_urad_per_s * t + j.sigma_y_urad * z[1]) * _URAD)


def _vibration(scene: Scene, t: float, rng: np.random.Generator) -> tuple[float, float]:
    v = scene.vibration
    if isinstance(v, SinusoidVibration):
        s = math.sin(2.0 * math.pi * v.frequency_hz * t + math.radians(v.phase_deg))
        return v.amplitude_x_urad * s * _URAD, v.amplitude_y_urad * s * _URAD
    if isinstance(v, GaussianVibration):
        z = rng.standard_normal(2)
        return v.sigma_x_urad * z[0] * _URAD, v.sigma_y_urad * z[1] * _URAD
    raise ValueError(f"vibration.type={v.type!r} has no per-frame model; valid types: sinusoid, gaussian")


def draw_tilts(scene: Scene, index: int, jitter_rng: np.random.Generator,
               vibration_rng: np.random.Generator) -> FrameTilts:
    """The tilts of frame ``index`` from the scene's declared ``[jitter]`` and ``[vibration]``.

    Parameters
    ----------
    scene : Scene
        Supplies the tables and ``detector.frame_rate_hz`` (frame ``index`` is at ``index / rate`` s).
    index : int
        Frame index, >= 0.
    jitter_rng, vibration_rng : numpy.random.Generator
        The frame's streams for the jitter and the vibration; an undeclared effect draws nothing.

    Returns
    -------
    FrameTilts
    """
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
        raise ValueError(f"index={index!r} must be an int >= 0")
    t = int(index) / scene.detector.frame_rate_hz
    beam = _jitter(scene, t, jitter_rng) if scene.jitter is not None else (0.0, 0.0)
    wedge = receiver = (0.0, 0.0)
    if scene.vibration is not None:
        tilt = _vibration(scene, t, vibration_rng)
        if scene.vibration.target == "wedge":
            wedge = tilt
        else:
            receiver = tilt
    return FrameTilts(beam_tilt_rad=beam, wedge_tilt_rad=wedge, receiver_tilt_rad=receiver)
