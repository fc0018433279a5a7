"""Pupil sampling, the Seidel phase basis and the sampling checks, in float64 numpy.

Conventions (docs/conventions.md): pupil coordinates ``rho = (u, v)`` in units of the pupil radius R, ``u`` along
the window's +x (column) axis and ``v`` along +y (row).  The Gaussian amplitude is
``A = exp(-(u^2 + v^2) / a^2)`` with ``a = w0 / R``.  The phase, in radians, is

    Phi = S1 rho^4 + S2 rho^3 cos t + S3 rho^2 cos 2t + S4 rho^2 + S5 rho cos t,

with ``t`` measured from the meridional direction at field azimuth ``phi`` (``t = 0`` is +x for
``phi = 0``).  With ``u' = u cos phi + v sin phi`` and ``v' = -u sin phi + v cos phi`` this is the linear
form ``Phi = c . basis`` over the eight maps of :data:`BASIS_NAMES`, so the rotation costs nothing.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["BASIS_NAMES", "WINDOW_FRAME_ATOL_RAD", "PupilGrid", "make_pupil_grid", "seidel_coefficients", "phase_gradient",
           "subpixel_nodes", "alias_energy_fraction", "AliasCheck", "gradient_basis", "validate_azimuth",
           "window_frame_seidel"]

BASIS_NAMES = ("r4", "r2u", "r2v", "u2-v2", "2uv", "r2", "u", "v")
_STOP_EDGE_SUPERSAMPLE = 16

WINDOW_FRAME_ATOL_RAD = 0.02
"""Largest distance (rad) of a prior's azimuth from a multiple of pi at which the consumers of five
window-frame coefficients (the paper-design networks, the spacing roster, dataset-from-campaign) snap it
onto that multiple (:func:`window_frame_seidel` with ``atol``): a relative coefficient error of at most
that angle, twice it for astigmatism. The bench's pointing jitter moves its spots' azimuths by up to
~1e-2 rad off pi; 0.02 rad keeps the snapping error at the level of a 1-2 % calibration."""


@dataclass(frozen=True)
class PupilGrid:
    """A midpoint grid over ``[-extent, extent]^2`` in pupil units (symmetric about the centre).

    Attributes
    ----------
    coords : (N,) float64, sample positions along u (and v).
    step : float, grid spacing in pupil units.
    amplitude : (N, N) float64, field amplitude times the stop's area coverage, indexed [v, u].
    basis : (8, N, N) float64, the Seidel basis maps of :data:`BASIS_NAMES`.
    energy : float, ``integral |E|^2 d^2 rho`` over the pupil: ``sum A^2 c step^2`` with ``c`` the
        covered area fraction of each cell (``amplitude = A c`` is the field integral over the cell,
        its square is not the cell's energy where the stop cuts it).
    """

    coords: np.ndarray
    step: float
    amplitude: np.ndarray
    basis: np.ndarray
    energy: float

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
    gauss = np.exp(-r2 / (a * a))
    coverage = _stop_coverage(coords, step) if stop else np.ones_like(gauss)
    amplitude = gauss * coverage
    energy = float((gauss * gauss * coverage).sum()) * step * step
    ones = np.ones_like(r2)
    basis = np.stack([r2 * r2, r2 * u * ones, r2 * v * ones, (u * u - v * v) * ones, 2 * u * v * ones,
                      r2, u * ones, v * ones])
    return PupilGrid(coords=coords, step=step, amplitude=amplitude, basis=basis, energy=energy)


def seidel_coefficients(seidel: np.ndarray, azimuth_rad: np.ndarray) -> np.ndarray:
    """Map Seidel vectors (B, 5) and field azimuths (B,) to the (B, 8) weights of the basis maps."""
    s1, s2, s3, s4, s5 = (seidel[:, i] for i in range(5))
    c, s = np.cos(azimuth_rad), np.sin(azimuth_rad)
    c2, s2_ = np.cos(2 * azimuth_rad), np.sin(2 * azimuth_rad)
    return np.stack([s1, s2 * c, s2 * s, s3 * c2, s3 * s2_, s4, s5 * c, s5 * s], axis=1)


def validate_azimuth(azimuth_rad: Any, n: int) -> np.ndarray:
    """Check and convert the ``azimuth_rad`` argument of the estimator interface.

    Parameters
    ----------
    azimuth_rad : float or array_like or None
        Azimuth of the priors' aberration frame in radians, a scalar (every spot) or ``(B,)``, finite;
        ``None`` is 0 (the window's axes).
    n : int
        The batch size ``B``.

    Returns
    -------
    numpy.ndarray
        ``(B,)`` float64 azimuths (zeros for ``None``).

    Raises
    ------
    ValueError
        Naming ``azimuth_rad``, for a shape other than ``()`` or ``(B,)`` or a non-finite entry.
    """
    if azimuth_rad is None:
        return np.zeros(n)
    try:
        arr = np.asarray(azimuth_rad, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"azimuth_rad: {azimuth_rad!r} is not a real number or array of them ({err})") from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"azimuth_rad: shape {arr.shape} must be () or ({n},) (one azimuth in radians per spot)")
    bad = ~np.isfinite(arr)
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(f"azimuth_rad: entry {k} is {float(arr[k])!r}; every azimuth must be a finite angle in radians")
    return np.array(arr)


def window_frame_seidel(seidel: Any, azimuth_rad: Any, atol: float = 1e-9) -> np.ndarray:
    """The five Seidel coefficients of rotated priors in the window's own axes (azimuth 0).

    The pupil phase of the spot model is ``S1 rho^4 + S2 rho^3 cos(t - phi) + S3 rho^2 cos(2 (t - phi))
    + S4 rho^2 + S5 rho cos(t - phi)`` for priors at azimuth ``phi``. Five coefficients in the window's
    axes (``phi = 0``) express it exactly only where ``phi`` is a multiple of ``pi``: ``phi = 0 (mod 2 pi)``
    gives ``(S1, S2, S3, S4, S5)`` and ``phi = pi (mod 2 pi)`` gives ``(S1, -S2, S3, S4, -S5)``
    (``cos(2 (t - pi)) = cos(2 t)``). Any other azimuth needs the sine components of coma, astigmatism
    and tilt, which a five-number condition vector does not have.

    Parameters
    ----------
    seidel : array_like
        ``(B, 5)`` finite Seidel coefficients in radians, in the frame at ``azimuth_rad``.
    azimuth_rad : float or array_like or None
        Scalar or ``(B,)`` radians (``None`` is 0).
    atol : float
        How far, in radians, an azimuth may lie from the nearest multiple of ``pi`` (>= 0). Snapping an
        azimuth ``k pi + d`` to ``k pi`` changes the phase at the pupil edge by at most ``|S2 d|`` (coma),
        ``|2 S3 d|`` (astigmatism) and ``|S5 d|`` (tilt), to first order in ``d``: a relative error of
        ``|d|`` (``2 |d|`` for astigmatism) per coefficient. A caller whose calibration is good to 1 %
        may pass an ``atol`` of a few ``1e-3`` rad and stay within its calibration error.

    Returns
    -------
    numpy.ndarray
        ``(B, 5)`` float64 window-frame coefficients.

    Raises
    ------
    ValueError
        Naming ``azimuth_rad`` (with the first offending entry and ``atol``) where an azimuth is farther
        than ``atol`` from every multiple of ``pi``; naming ``seidel`` or ``atol`` for bad values.
    """
    s = np.asarray(seidel, dtype=np.float64)
    if s.ndim != 2 or s.shape[1] != 5:
        raise ValueError(f"seidel: shape {s.shape} must be (B, 5) (S1..S5 in radians)")
    if not np.all(np.isfinite(s)):
        raise ValueError("seidel: every coefficient must be finite")
    if not (isinstance(atol, (int, float)) and np.isfinite(atol) and atol >= 0):
        raise ValueError(f"atol: {atol!r} must be a finite number >= 0 (radians)")
    phi = validate_azimuth(azimuth_rad, s.shape[0])
    half_turns = np.round(phi / np.pi)
    off = np.abs(phi - half_turns * np.pi)
    if np.any(off > atol):
        k = int(np.argmax(off > atol))
        raise ValueError(
            f"azimuth_rad: entry {k} is {float(phi[k])!r} rad, {off[k]:.3g} rad from the nearest multiple of pi "
            f"(atol {atol:g}); five window-frame coefficients are exact only at azimuth 0 or pi (mod 2 pi)"
        )
    sign = np.where(half_turns % 2 == 0, 1.0, -1.0)
    out = s.copy()
    out[:, 1] *= sign
    out[:, 4] *= sign
    return out


def gradient_basis(grid: PupilGrid) -> np.ndarray:
    """d(basis)/du and d(basis)/dv, (2, 8, N, N): the phase gradient is linear in the basis weights."""
    u = grid.coords[None, :]
    v = grid.coords[:, None]
    r2 = u * u + v * v
    one, zero = np.ones_like(r2), np.zeros_like(r2)
    du = [4 * r2 * u, r2 + 2 * u * u, 2 * u * v, 2 * u * one, 2 * v * one, 2 * u * one, one, zero]
    dv = [4 * r2 * v, 2 * u * v, r2 + 2 * v * v, -2 * v * one, 2 * u * one, 2 * v * one, zero, one]
    return np.stack([np.stack(du), np.stack(dv)])


def phase_gradient(grid: PupilGrid, coeffs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gradient (dPhi/du, dPhi/dv) in rad per pupil unit, each (B, N, N), for basis weights (B, 8)."""
    g = gradient_basis(grid)
    n = grid.coords.size
    du = (coeffs @ g[0].reshape(8, -1)).reshape(-1, n, n)
    dv = (coeffs @ g[1].reshape(8, -1)).reshape(-1, n, n)
    return du, dv


#: Batches of at most this many spots are checked with numpy rather than Dr.Jit (:class:`AliasCheck`).
SMALL_BATCH = 16


class AliasCheck:
    """Pre-computed form of :func:`alias_energy_fraction` for repeated calls on one grid.

    Only the pupil points that carry the energy matter: the faintest points whose summed energy is below
    ``neglect`` (a fraction of the total, far below any tolerance) are dropped once, here.  With a Dr.Jit
    tensor type (``tensor``) the check runs as fused, multi-threaded Dr.Jit kernels in that precision;
    float32 there is safe because only which side of a bound each landing point falls matters, and the
    bounds carry a margin of two lambda f / D.
    """

    def __init__(self, grid: PupilGrid, neglect: float = 1e-12, tensor=None) -> None:
        energy = (grid.amplitude ** 2).ravel()
        order = np.argsort(energy)
        cumulative = np.cumsum(energy[order]) / energy.sum()
        keep = np.sort(order[cumulative > neglect])
        g = gradient_basis(grid).reshape(2, 8, -1)
        self._energy = energy[keep] / energy.sum()
        self._step = grid.step
        self._tensor = tensor
        # The numpy path's precision: the tensor's when there is one (small batches run in numpy).
        self._dt = np.float64 if tensor is None or "64" in tensor.__name__ else np.float32
        self._grad_np = [np.ascontiguousarray(g[a][:, keep], dtype=self._dt) for a in (0, 1)]
        if tensor is not None:
            import drjit as dr

            self._dr = dr
            self._grad_t = [tensor(x) for x in self._grad_np]
            self._energy_t = tensor(np.ascontiguousarray(self._energy[:, None], dtype=self._dt))

    def __call__(self, coeffs: np.ndarray, centres: np.ndarray, window: int, p: float) -> np.ndarray:
        period = 2.0 * p / self._step
        margin = 2.0 * p
        # landing positions x_L are safe inside (hi - period + margin, lo + period - margin)
        lower = [window - 0.5 - centres[:, a] - period + margin for a in (0, 1)]
        upper = [-0.5 - centres[:, a] + period - margin for a in (0, 1)]
        scale = p / np.pi
        if self._tensor is None or coeffs.shape[0] <= SMALL_BATCH:
            # numpy for a few spots (a Dr.Jit launch costs more than the check), in the tensor's precision.
            bad = np.zeros((coeffs.shape[0], self._energy.size), dtype=bool)
            for a in (0, 1):
                x_l = (coeffs * scale).astype(self._dt) @ self._grad_np[a]
                bad |= (x_l <= lower[a][:, None]) | (x_l >= upper[a][:, None])
            return bad.astype(np.float64) @ self._energy
        dr, T, dt = self._dr, self._tensor, self._dt
        c = T(np.ascontiguousarray(coeffs * scale, dtype=dt))
        bad = None
        for a in (0, 1):
            x_l = dr.matmul(c, self._grad_t[a])
            lo = T(np.ascontiguousarray(lower[a][:, None], dtype=dt))
            hi = T(np.ascontiguousarray(upper[a][:, None], dtype=dt))
            side = (x_l <= lo) | (x_l >= hi)
            bad = side if bad is None else bad | side
        frac = dr.matmul(dr.select(bad, T(1.0), T(0.0)), self._energy_t)
        return np.asarray(frac, dtype=np.float64).reshape(-1)


def alias_energy_fraction(grid: PupilGrid, coeffs: np.ndarray, centres: np.ndarray, window: int,
                          p: float) -> np.ndarray:
    """Fraction of each spot's pupil energy whose light could alias into the window.

    The pupil sum makes the image periodic with period ``P = 2 p / step`` pixels.  Light from pupil
    point rho lands, by geometric optics, at ``x_L = (p / pi) grad Phi`` from the paraxial point.  Its
    aliases ``x_L +- P`` miss the window ``[x_lo, x_hi]`` (relative to the paraxial point) when
    ``x_hi - P + m < x_L < x_lo + P - m`` on both axes, with a margin ``m = 2 p`` (two lambda f / D) for
    the blur of each pupil patch.  Returns (B,) float64.
    """
    return AliasCheck(grid)(coeffs, centres, window, p)


def subpixel_nodes(q: int, rule: str) -> tuple[np.ndarray, np.ndarray]:
    """Nodes (offsets in pixels within [-0.5, 0.5]) and weights (summing to 1) of the pixel integral."""
    if rule == "gauss-legendre":
        x, w = np.polynomial.legendre.leggauss(q)
        return 0.5 * x, 0.5 * w
    if rule == "midpoint":
        return (np.arange(q) + 0.5) / q - 0.5, np.full(q, 1.0 / q)
    raise ValueError(f"subpixel_rule must be 'gauss-legendre' or 'midpoint', got {rule!r}")
