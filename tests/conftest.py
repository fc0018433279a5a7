"""Shared by every test folder: ``tests/`` on ``sys.path`` for :mod:`stat_checks`, and the ``spots`` fixture:
spots computed in the tests themselves, pixel-integrated 2-D Gaussians (erf), batched."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.special import erf

_TESTS = str(Path(__file__).resolve().parent)
if _TESTS not in sys.path:
    sys.path.insert(0, _TESTS)


def gaussian_windows(
    x0: np.ndarray | float,
    y0: np.ndarray | float,
    sigma: float = 1.6,
    size: int = 32,
    flux: np.ndarray | float = 1e4,
    background: float = 0.0,
) -> np.ndarray:
    """``(B, size, size)`` float64 pixel-integrated Gaussians of total ``flux`` at window ``(x0, y0)`` px.

    Pixel ``j`` covers ``[j - 1/2, j + 1/2]``; each pixel holds ``flux`` times the Gaussian's integral over
    it, plus ``background`` per pixel.
    """
    x0, y0 = np.atleast_1d(np.asarray(x0, float)), np.atleast_1d(np.asarray(y0, float))
    flux = np.broadcast_to(np.asarray(flux, float), x0.shape)
    edges = np.arange(size + 1) - 0.5
    ex = np.diff(0.5 * erf((edges[None] - x0[:, None]) / (np.sqrt(2) * sigma)), axis=1)
    ey = np.diff(0.5 * erf((edges[None] - y0[:, None]) / (np.sqrt(2) * sigma)), axis=1)
    return flux[:, None, None] * ey[:, :, None] * ex[:, None, :] + background


@pytest.fixture
def spots():
    """The :func:`gaussian_windows` maker."""
    return gaussian_windows
