"""Estimator windows: origins, centring, staying inside the frame, and exact frame/window coordinates."""
from __future__ import annotations

import numpy as np
import pytest
from detection_frames import simple_frame

from simulator.detection import cut_windows, window_origins

W = 32


def _cog(image: np.ndarray, x0: float = 0.0, y0: float = 0.0) -> np.ndarray:
    rows, cols = np.indices(image.shape)
    total = image.sum()
    return np.array([(image * (cols + x0)).sum() / total, (image * (rows + y0)).sum() / total])


def test_origin_plus_window_cog_equals_frame_cog():
    rng = np.random.default_rng(21)
    shape = (256, 320)
    centres = np.array([[40.2, 50.7], [2.1, 100.4], [318.6, 254.9], [160.5, 3.5], [200.0, 200.0]])
    frame = simple_frame(shape, centres, 5e4, rng).astype(np.float64) - 20.0
    windows, origins = cut_windows(frame, centres, W)
    assert windows.dtype == np.float64 and windows.shape == (len(centres), W, W)
    assert origins.dtype == np.int64
    for window, (ox, oy) in zip(windows, origins):
        region = frame[oy:oy + W, ox:ox + W]
        np.testing.assert_array_equal(window, region)
        rows, cols = np.mgrid[oy:oy + W, ox:ox + W]
        frame_cog = np.array([(region * cols).sum(), (region * rows).sum()]) / region.sum()
        np.testing.assert_allclose(_cog(window) + [ox, oy], frame_cog, rtol=0, atol=1e-9)


def test_windows_centre_the_spot_and_stay_inside_the_frame():
    rng = np.random.default_rng(22)
    shape = (300, 200)
    centres = np.column_stack([rng.uniform(-3.0, 203.0, 500), rng.uniform(-3.0, 303.0, 500)])
    origins, clipped = window_origins(centres, W, shape)
    assert np.all(origins >= 0)
    assert np.all(origins[:, 0] <= 200 - W) and np.all(origins[:, 1] <= 300 - W)
    offset = centres - origins - 0.5 * (W - 1)
    assert np.all(np.abs(offset[~clipped]) <= 0.5 + 1e-12)
    # ox = floor(c - 15) for W = 32: inside the frame for 15 <= c < cols - 16.
    inside = (centres[:, 0] >= 15.0) & (centres[:, 0] < 200 - 16.0) & (centres[:, 1] >= 15.0) & (
        centres[:, 1] < 300 - 16.0)
    np.testing.assert_array_equal(clipped, ~inside)


def test_windows_are_copies():
    frame = np.arange(64 * 64, dtype=np.float32).reshape(64, 64)
    windows, _ = cut_windows(frame, [[30.0, 30.0]], 16)
    windows[0] = -1.0
    assert frame.min() == 0.0


def test_bad_window_or_centres_raise_value_error():
    frame = np.zeros((64, 48))
    with pytest.raises(ValueError, match="window"):
        cut_windows(frame, [[10.0, 10.0]], 49)
    with pytest.raises(ValueError, match="centres"):
        cut_windows(frame, [[np.nan, 10.0]], 32)
    with pytest.raises(ValueError, match="centres"):
        cut_windows(frame, [[1.0, 2.0, 3.0]], 32)
    with pytest.raises(ValueError, match="frame"):
        cut_windows(np.full((64, 64), np.inf), [[10.0, 10.0]], 32)
