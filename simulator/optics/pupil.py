"""Pupil sampling, the Seidel phase basis and the sampling checks, in float64 numpy.

Conventions (DESIGN.md): pupil coordinates ``rho = (u, v)`` in units of the pupil radius R, ``u`` along
the window's +x (column) axis and ``v`` along +y (row).  The Gaussian amplitude is
``A = exp(-(u^2 + v^2) / a^2)`` with ``a = w0 / R``.  The phase, in radians, is

    Phi = S1 rho^4 + S2 rho^3 cos t + S3 rho^2 cos 2t + S4 rho^2 + S5 rho cos t,

with ``t`` measured from the meridional direction at field azimuth ``phi`` (``t = 0`` is +x for
``phi = 0``).  With ``u' = u cos phi + v sin phi`` and ``v' = -u sin phi + v cos phi`` this is the linear
form ``Phi = c . basis`` over the eight maps of :data:`BASIS_NAMES`, so the rotation costs nothing.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["BASIS_NAMES", "PupilGrid", "make_pupil_grid", "seidel_coefficients", "phase_gradient",
           "subpixel_nodes", "alias_energy_fraction"]

BASIS_NAMES = ("r4", "r2u", "r2v", "u2-v2", "2uv", "r2", "u", "v")
_STOP_EDGE_SUPERSAMPLE = 16


@dataclass(frozen=True)
class PupilGrid:
    """A midpoint grid over ``[-extent, extent]^2`` in pupil units (symmetric about the centre).

    Attributes
    ----------
    coords : (N,) float64, sample positions along u (and v).
    step : float, grid spacing in pupil units.
    amplitude : (N, N) float64, field amplitude times the stop's area coverage, indexed [v, u].
    basis : (8, N, N) float64, the Seidel basis maps of :data:`BASIS_NAMES`.
    """

    coords: np.ndarray
    step: float
    amplitude: np.ndarray
    basis: np.ndarray

    @property
    def extent(self) -> float:
        return float(self.coords[-1] + 0.5 * self.step)


def _stop_coverage(coords: np.ndarray, step: float) -> np.ndarray:
    """Fraction of each grid cell inside the unit disc (grey edge, converges faster than a binary mask)."""
    n = _STOP_EDGE_SUPERSAMPLE
    sub = (np.arange(n) + 0.5) / n - 0.5
    fine = (coords[:, None] + step * sub[None, :]).ravel()
    inside = (fine[None, :] ** 2 + fine[:, None] ** 2) <= 1.0
    return inside.reshape(coords.size, n, coords.size, n).mean(axis=(1, 3))


def make_pupil_grid(n: int, w0_over_r: float, stop: bool, tail_amplitude: float) -> PupilGrid:
    """Build the pupil grid for ``n`` samples per axis.

    Without a stop the grid extends to ``r = a sqrt(ln(1 / tail_amplitude))``, where the Gaussian has
    fallen to ``tail_amplitude``; with a stop it covers the unit disc and cells cut by the rim carry their
    covered area fraction.
    """
    a = float(w0_over_r)
    extent = 1.0 if stop else a * np.sqrt(np.log(1.0 / tail_amplitude))
    step = 2.0 * extent / n
    coords = -extent + (np.arange(n) + 0.5) * step
    u = coords[None, :]
    v = coords[:, None]
    r2 = u * u + v * v
    amplitude = np.exp(-r2 / (a * a))
    if stop:
        amplitude = amplitude * _stop_coverage(coords, step)
    ones = np.ones_like(r2)
    basis = np.stack([r2 * r2, r2 * u * ones, r2 * v * ones, (u * u - v * v) * ones, 2 * u * v * ones,
                      r2, u * ones, v * ones])
    return PupilGrid(coords=coords, step=step, amplitude=amplitude, basis=basis)


def seidel_coefficients(seidel: np.ndarray, azimuth_rad: np.ndarray) -> np.ndarray:
    """Map Seidel vectors (B, 5) and field azimuths (B,) to the (B, 8) weights of the basis maps."""
    s1, s2, s3, s4, s5 = (seidel[:, i] for i in range(5))
    c, s = np.cos(azimuth_rad), np.sin(azimuth_rad)
    c2, s2_ = np.cos(2 * azimuth_rad), np.sin(2 * azimuth_rad)
    return np.stack([s1, s2 * c, s2 * s, s3 * c2, s3 * s2_, s4, s5 * c, s5 * s], axis=1)


def phase_gradient(grid: PupilGrid, coeffs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gradient (dPhi/du, dPhi/dv) in rad per pupil unit, each (B, N, N), for basis weights (B, 8)."""
    u = grid.coords[None, None, :]
    v = grid.coords[None, :, None]
    r2 = u * u + v * v
    k = [coeffs[:, i][:, None, None] for i in range(8)]
    du = k[0] * 4 * r2 * u + k[1] * (r2 + 2 * u * u) + k[2] * 2 * u * v + k[3] * 2 * u + k[4] * 2 * v \
        + k[5] * 2 * u + k[6]
    dv = k[0] * 4 * r2 * v + k[1] * 2 * u * v + k[2] * (r2 + 2 * v * v) - k[3] * 2 * v + k[4] * 2 * u \
        + k[5] * 2 * v + k[7]
    return du, dv


def alias_energy_fraction(grid: PupilGrid, coeffs: np.ndarray, centres: np.ndarray, window: int,
                          p: float) -> np.ndarray:
    """Fraction of each spot's pupil energy whose light could alias into the window.

    The pupil sum makes the image periodic with period ``P = 2 p / step`` pixels.  Light from pupil
    point rho lands, by geometric optics, at ``x_L = (p / pi) grad Phi`` from the paraxial point.  Its
    aliases ``x_L +- P`` miss the window ``[x_lo, x_hi]`` (relative to the paraxial point) when
    ``x_hi - P + m < x_L < x_lo + P - m`` on both axes, with a margin ``m = 2 p`` (two lambda f / D) for
    the blur of each pupil patch.  Returns (B,) float64.
    """
    period = 2.0 * p / grid.step
    margin = 2.0 * p
    du, dv = phase_gradient(grid, coeffs)
    energy = grid.amplitude ** 2
    bad = np.zeros(du.shape, dtype=bool)
    for axis, g in ((0, du), (1, dv)):
        lo = (-0.5 - centres[:, axis])[:, None, None]
        hi = (window - 0.5 - centres[:, axis])[:, None, None]
        x_l = (p / np.pi) * g
        bad |= (x_l <= hi - period + margin) | (x_l >= lo + period - margin)
    return (bad * energy).sum(axis=(1, 2)) / energy.sum()


def subpixel_nodes(q: int, rule: str) -> tuple[np.ndarray, np.ndarray]:
    """Nodes (offsets in pixels within [-0.5, 0.5]) and weights (summing to 1) of the pixel integral."""
    if rule == "gauss-legendre":
        x, w = np.polynomial.legendre.leggauss(q)
        return 0.5 * x, 0.5 * w
    if rule == "midpoint":
        return (np.arange(q) + 0.5) / q - 0.5, np.full(q, 1.0 / q)
    raise ValueError(f"subpixel_rule must be 'gauss-legendre' or 'midpoint', got {rule!r}")
