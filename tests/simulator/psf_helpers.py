"""Helpers shared by the spot-model tests: an independent centroid and the peak-relative error."""
import numpy as np


def cog(windows: np.ndarray) -> np.ndarray:
    """Centre of gravity (B, 2) as (x, y) in window pixels (x = column, pixel centres at integers)."""
    h, w = windows.shape[-2:]
    rows, cols = np.mgrid[0:h, 0:w]
    total = windows.sum(axis=(-2, -1))
    return np.stack([(windows * cols).sum(axis=(-2, -1)) / total,
                     (windows * rows).sum(axis=(-2, -1)) / total], axis=-1)


def peak_relative_error(image: np.ndarray, reference: np.ndarray) -> float:
    return float(np.abs(image - reference).max() / np.abs(reference).max())
