"""Test frames for detection: spot-model windows added into a frame at traced positions, plus detector noise.

Independent of the full-frame renderer: each spot is a ``RENDER_WINDOW``-px window of the spot model
(holding > 0.99999 of its energy at the bench's sampling) placed with an integer origin, so its paraxial
point in the frame is exactly the traced position.
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from simulator.detector import DetectorNoise
from simulator.optics import SpotModel

SCENES = Path(__file__).resolve().parents[2] / "scenes"
RENDER_WINDOW = 48


@functools.lru_cache(maxsize=4)
def spot_model(p: float, w0_over_r: float) -> SpotModel:
    return SpotModel(p, w0_over_r, window=RENDER_WINDOW)


def expected_frame(shape, sampling, xy, seidel, azimuth, signal_e) -> np.ndarray:
    """Expected photo-electrons (no background): spots of total ``signal_e[k]`` e- at frame ``xy[k]``."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    frame = np.zeros(shape)
    if xy.shape[0] == 0:
        return frame
    w = RENDER_WINDOW
    origins = np.floor(xy).astype(int) - w // 2 + 1
    windows = spot_model(*sampling)(np.asarray(seidel, dtype=np.float64).reshape(-1, 5), xy - origins,
                                    np.asarray(azimuth, dtype=np.float64).reshape(-1))
    for k, (ox, oy) in enumerate(origins):
        r0, c0 = max(oy, 0), max(ox, 0)
        r1, c1 = min(oy + w, shape[0]), min(ox + w, shape[1])
        frame[r0:r1, c0:c1] += signal_e[k] * windows[k, r0 - oy:r1 - oy, c0 - ox:c1 - ox]
    return frame


def scene_frame(scene, spots, rng: np.random.Generator, stages=None, signal_scale: float = 1.0) -> np.ndarray:
    """A noisy float32 frame of ``scene`` holding the traced ``spots`` (``Spot`` objects of the trace).

    ``stages`` restricts the scene's detector stages (e.g. ``("background", "shot", "read")`` for a frame
    in e- without saturation); ``None`` applies them all (ADU with ``[detector.adc]``).
    """
    det = scene.detector
    xy = [[s.x_px, s.y_px] for s in spots]
    signal = [scene.laser.signal_e * signal_scale * s.relative_power for s in spots]
    expected = expected_frame((det.height_px, det.width_px), scene.psf_sampling(), xy,
                              [s.seidel_rad for s in spots], [s.seidel_azimuth_rad for s in spots], signal)
    tables = scene.detector_noise_tables()
    if stages is not None:
        tables = {k: v for k, v in tables.items() if k in stages}
    return DetectorNoise.from_tables(tables)(expected, rng, dtype=np.float32)


def simple_frame(shape, xy, signal_e, rng: np.random.Generator, background_e=20.0, read_e=5.0,
                 seidel=None, sampling=(1.5, 0.5)) -> np.ndarray:
    """A noisy float32 frame in e- of unaberrated (or ``seidel``) spots at ``xy`` on a uniform background."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    n = xy.shape[0]
    seidel = np.zeros((n, 5)) if seidel is None else np.broadcast_to(np.asarray(seidel, float), (n, 5))
    expected = expected_frame(shape, sampling, xy, seidel, np.zeros(n), np.broadcast_to(signal_e, (n,)))
    noise = DetectorNoise.from_tables({"background": {"level_e": background_e}, "shot": {},
                                       "read": {"sigma_e": read_e}})
    return noise(expected, rng, dtype=np.float32)
