"""A stand-in frame renderer: Gaussian spots with shot and read noise, for exercising campaigns and I/O.

It follows the ``render_frame(i) -> (image, truth)`` contract of :func:`run_campaign` without the optics:
tests, benchmarks of the I/O and examples use it where the physics is beside the point.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.special import erf

from simulator import validate
from simulator.campaign.rng import frame_rng

__all__ = ["GaussianSpotFrames"]


def _pixel_integrated_gaussian(n: int, centre: float, sigma: float) -> np.ndarray:
    """Fraction of a unit 1-D Gaussian falling in each pixel ``[k - 1/2, k + 1/2]``, k = 0..n-1."""
    edges = (np.arange(n + 1) - 0.5 - centre) / (np.sqrt(2.0) * sigma)
    return 0.5 * np.diff(erf(edges))


@dataclass(frozen=True)
class GaussianSpotFrames:
    """Frames of ``n_spots`` Gaussian spots at random positions, with Poisson and Gaussian noise.

    Frame ``i`` depends only on ``frame_rng(seed, i)``.  Positions are uniform in the frame, at least
    ``4 sigma_px`` from its edges; ``(x, y)`` in pixels, x = column, pixel centres at integers.

    Parameters
    ----------
    seed
        Campaign seed.
    shape
        Frame shape ``(rows, cols)``.
    n_spots, sigma_px, signal_e, background_e, read_noise_e
        Spots per frame, Gaussian sigma (px), photo-electrons per spot, per-pixel background
        (photo-electrons) and read noise sigma (electrons).
    """

    seed: int
    shape: tuple[int, int] = (64, 64)
    n_spots: int = 2
    sigma_px: float = 1.5
    signal_e: float = 1.0e4
    background_e: float = 10.0
    read_noise_e: float = 3.0

    def __post_init__(self) -> None:
        validate.integer("seed", self.seed, 0)
        validate.integer("n_spots", self.n_spots, 0)
        sigma = validate.number("sigma_px", self.sigma_px, 0.0, low_open=True)
        validate.number("signal_e", self.signal_e, 0.0, low_open=True)
        validate.number("background_e", self.background_e, 0.0)
        validate.number("read_noise_e", self.read_noise_e, 0.0)
        rows, cols = self.shape
        if min(rows, cols) <= 2 * 4.0 * sigma + 1:
            raise validate.fail("shape", f"larger than 2 * 4 sigma_px + 1 = {2 * 4.0 * sigma + 1} px", self.shape)

    def __call__(self, index: int) -> tuple[np.ndarray, dict[str, Any]]:
        """Render frame ``index``: a float32 image ``[row, col]`` in electrons and its truth."""
        rng = frame_rng(self.seed, index)
        rows, cols = self.shape
        margin = 4.0 * self.sigma_px
        xy = rng.uniform([margin, margin], [cols - 1 - margin, rows - 1 - margin], size=(self.n_spots, 2))
        expected = np.full(self.shape, self.background_e, dtype=np.float64)
        for x, y in xy:
            expected += self.signal_e * np.outer(_pixel_integrated_gaussian(rows, y, self.sigma_px),
                                                 _pixel_integrated_gaussian(cols, x, self.sigma_px))
        image = rng.poisson(expected) + rng.normal(0.0, self.read_noise_e, self.shape)
        spots = [{"path": f"spot-{k}", "position_px": [float(x), float(y)], "seidel_rad": [0.0] * 5,
                  "power": 1.0} for k, (x, y) in enumerate(xy)]
        return image.astype(np.float32), {"spots": spots}
