"""Batched 2-D Gaussian fit (GFit) by Levenberg-Marquardt, in numpy float64.

The model is a pixel-integrated, axis-aligned Gaussian plus a constant background::

    M_ij = A * Ey_i * Ex_j + b,   Ex_j = Phi((j + 1/2 - x0) / sx) - Phi((j - 1/2 - x0) / sx)

(``Phi`` the standard normal CDF, pixel ``j`` covering ``[j - 1/2, j + 1/2]``, likewise ``Ey`` in the row
index with ``y0, sy``), so ``A`` is the spot's total flux on the infinite plane. The model is separable,
hence every Jacobian column is a sum of outer products ``u (x) v`` of a row and a column profile, and the
normal matrix follows from ``H + W``-long dot products: one iteration costs ``O(P H W)`` per spot, not
``O(P^2 H W)``.
"""
from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, Literal

import numpy as np
from scipy.special import ndtr

from estimator.base import Estimate, Estimator, Flag, register, validate_inputs
from estimator.classic import AdaptiveThresholdCoG, border_statistics
from estimator.lm import CONVERGED, MAX_ITER, LMSettings, levenberg_marquardt
from simulator import validate

__all__ = ["GaussianFit", "gaussian_profile"]

_INV_SQRT_2PI = 1.0 / np.sqrt(2.0 * np.pi)
# Jacobian terms: (x0, y0, log sx, log sy, A, b), each the outer product U[t] (x) V[t].
_N_TERMS = 6
_MAPS = {
    "elliptical": np.eye(_N_TERMS),
    "circular": np.array(
        [
            [1, 0, 0, 0, 0, 0],
            [0, 1, 0, 0, 0, 0],
            [0, 0, 1, 1, 0, 0],
            [0, 0, 0, 0, 1, 0],
            [0, 0, 0, 0, 0, 1],
        ],
        dtype=np.float64,
    ),
}


def gaussian_profile(centre: np.ndarray, log_sigma: np.ndarray, n: int) -> tuple[np.ndarray, ...]:
    """Pixel-integrated 1-D Gaussian over pixels ``0..n-1`` and its derivatives.

    Parameters
    ----------
    centre : numpy.ndarray
        ``(B,)`` centre in pixels (pixel centres at integers).
    log_sigma : numpy.ndarray
        ``(B,)`` natural log of the Gaussian sigma in pixels.
    n : int
        Number of pixels.

    Returns
    -------
    e, de_dcentre, de_dlogsigma : numpy.ndarray
        ``(B, n)`` fraction of unit flux in each pixel and its derivatives wrt ``centre`` and
        ``log_sigma``. Tails use the complementary CDF, so far pixels keep relative precision.
    """
    s = np.exp(log_sigma)[:, None]
    a = (np.arange(n + 1, dtype=np.float64)[None, :] - 0.5 - centre[:, None]) / s
    cdf, sf = ndtr(a), ndtr(-a)
    e = np.where(a[:, :-1] > 0, sf[:, :-1] - sf[:, 1:], cdf[:, 1:] - cdf[:, :-1])
    phi = _INV_SQRT_2PI * np.exp(-0.5 * a * a)
    de_dc = -(phi[:, 1:] - phi[:, :-1]) / s
    aphi = a * phi
    de_dls = -(aphi[:, 1:] - aphi[:, :-1])
    return e, de_dc, de_dls


@register("gfit")
@dataclasses.dataclass(frozen=True)
class GaussianFit(Estimator):
    """Least-squares fit of a 2-D Gaussian plus constant background, batched Levenberg-Marquardt.

    Rule: minimise ``sum_ij (I_ij - M_ij)^2`` (unweighted) over ``(x0, y0, log sx, log sy, A, b)``
    (``shape="elliptical"``, axis-aligned) or ``(x0, y0, log s, A, b)`` (``shape="circular"``), with
    ``M`` the pixel-integrated Gaussian of the module docstring.

    Start: the adaptive-threshold CoG (:class:`~estimator.classic.AdaptiveThresholdCoG`) for the
    centre, the second moment of its weights for the sigma, the border median for ``b`` and the
    background-subtracted window sum for ``A``. Steps: per-spot Marquardt damping
    ``(J^T J + lambda diag(J^T J)) delta = J^T r``, accepted only when the cost falls; each step is
    scaled so the centre moves at most ``max_step_px`` and ``log s`` at most 0.5, and ``s`` is kept in
    ``[min_sigma_px, max(H, W)]``. Stops when a lightly damped (``lambda <= 1``) step would move the
    centre less than ``tol_px`` (the step is taken if it lowers the cost), or when the damping exceeds
    1e12 (no downhill step left at float64 precision).

    Fallback: a fit whose centre leaves the window, whose flux ``A`` is not positive, or which turns
    non-finite returns the start and sets :attr:`~estimator.base.Flag.FALLBACK`
    (``estimate(...).count(Flag.FALLBACK)`` is the count); a fit at the iteration limit keeps its last
    iterate and sets ``NOT_CONVERGED``. ``sigma_xy`` is ``sqrt(diag((J^T J)^-1) * cost / (N - P))``
    at the solution (``inf`` for fallback and no-signal spots).

    Parameters
    ----------
    shape : {"elliptical", "circular"}
        Axis-aligned elliptical (default) or circular Gaussian.
    max_iter : int
        Iteration limit (default 50).
    tol_px : float
        Centre step below which the fit has converged (default 1e-7 px).
    max_step_px : float
        Largest centre move per iteration (default 1 px).
    min_sigma_px : float
        Lower bound of the Gaussian sigma (default 0.3 px).
    chunk : int
        Spots processed together (bounds memory to about ``10 chunk H W`` float64; default 2048).
    """

    needs: ClassVar[frozenset[str]] = frozenset()  # the windows alone

    shape: Literal["elliptical", "circular"] = "elliptical"
    max_iter: int = 50
    tol_px: float = 1e-7
    max_step_px: float = 1.0
    min_sigma_px: float = 0.3
    chunk: int = 2048

    def __post_init__(self) -> None:
        validate.choice("shape", self.shape, sorted(_MAPS))
        for field in ("tol_px", "max_step_px", "min_sigma_px"):
            validate.number(field, getattr(self, field), 0.0, low_open=True)
        for field in ("max_iter", "chunk"):
            validate.integer(field, getattr(self, field), 1)

    def _estimate_local(self, windows: np.ndarray, priors: np.ndarray | None) -> Estimate:
        return self._fit_all(windows)[0]

    def fit(self, windows: Any) -> tuple[Estimate, np.ndarray]:
        """Fit ``(B, H, W)`` windows (any real dtype; checked as by :meth:`estimate`): the window-pixel
        :class:`~estimator.base.Estimate` (no origins) and the fitted parameters ``(B, 6)`` float64
        ``(x0, y0, log sx, log sy, A, b)`` (``sx = sy`` for the circular shape; the start's centre and NaN
        elsewhere where no fit ran or it fell back)."""
        return self._fit_all(validate_inputs(windows)[0])

    def _fit_all(self, windows: np.ndarray) -> tuple[Estimate, np.ndarray]:
        start = AdaptiveThresholdCoG()._estimate_local(windows, None)
        xy = start.xy.copy()
        flags = start.flags.copy()
        sigma = np.full_like(xy, np.inf)
        params = np.full((xy.shape[0], _N_TERMS), np.nan)
        params[:, :2] = xy
        fit = np.flatnonzero(flags == Flag.OK)
        for lo in range(0, fit.size, self.chunk):
            idx = fit[lo : lo + self.chunk]
            xy[idx], sigma[idx], flags[idx], params[idx] = self._fit(windows[idx], start.xy[idx])
        return Estimate(xy, sigma, flags), params

    def _initial(self, windows: np.ndarray, centre: np.ndarray) -> np.ndarray:
        n, h, w = windows.shape
        bkg, noise = border_statistics(windows)
        weights = np.maximum(windows - (bkg + 3.0 * noise)[:, None, None], 0.0)
        total = np.maximum(weights.sum(axis=(1, 2)), 1e-300)
        var_x = np.einsum("nhw,nw->n", weights, (np.arange(w)[None, :] - centre[:, :1]) ** 2) / total
        var_y = np.einsum("nhw,nh->n", weights, (np.arange(h)[None, :] - centre[:, 1:]) ** 2) / total
        lim = (self.min_sigma_px, max(h, w) / 4.0)
        if self.shape == "circular":
            var_x = var_y = 0.5 * (var_x + var_y)
        sx = np.clip(np.sqrt(var_x), *lim)
        sy = np.clip(np.sqrt(var_y), *lim)
        flux = (windows - bkg[:, None, None]).sum(axis=(1, 2))
        peak_flux = (windows.max(axis=(1, 2)) - bkg) * 2.0 * np.pi * sx * sy
        amp = np.where(flux > 0, flux, np.maximum(peak_flux, 1e-300))
        return np.stack([centre[:, 0], centre[:, 1], np.log(sx), np.log(sy), amp, bkg], axis=1)

    def _terms(self, p: np.ndarray, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
        ex, ex_c, ex_l = gaussian_profile(p[:, 0], p[:, 2], w)
        ey, ey_c, ey_l = gaussian_profile(p[:, 1], p[:, 3], h)
        amp = p[:, 4:5]
        one_h, one_w = np.ones_like(ey), np.ones_like(ex)
        u = np.stack([amp * ey, amp * ey_c, amp * ey, amp * ey_l, ey, one_h], axis=1)
        v = np.stack([ex_c, ex, ex_l, ex, ex, one_w], axis=1)
        return u, v

    @staticmethod
    def _residual(data: np.ndarray, u: np.ndarray, v: np.ndarray, p: np.ndarray) -> np.ndarray:
        r = data - p[:, 5, None, None]
        r -= (u[:, 4] * p[:, 4, None])[:, :, None] * v[:, 4, None, :]
        return r

    def _expand(self, q: np.ndarray) -> np.ndarray:
        # Circular parameters (x0, y0, log s, A, b) -> the six-term layout with sx = sy.
        return q if self.shape == "elliptical" else q[:, [0, 1, 2, 2, 3, 4]]

    def _normal_equations(self, data, p):
        n, h, w = data.shape
        u, v = self._terms(p, h, w)
        r = self._residual(data, u, v, p)
        m = _MAPS[self.shape]
        gram = np.matmul(u, u.transpose(0, 2, 1)) * np.matmul(v, v.transpose(0, 2, 1))
        jtj = m @ gram @ m.T
        jtr = np.einsum("nth,nht->nt", u, np.matmul(r, v.transpose(0, 2, 1))) @ m.T
        return jtj, jtr, np.einsum("nhw,nhw->n", r, r)

    def _cost(self, data, p):
        u, v = self._terms(p, *data.shape[1:])
        r = self._residual(data, u, v, p)
        return np.einsum("nhw,nhw->n", r, r)

    def _fit(self, data: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, ...]:
        n, h, w = data.shape
        circ = self.shape == "circular"
        q = self._initial(data, centre)
        if circ:
            q = q[:, [0, 1, 2, 4, 5]]
        i_ls = [2] if circ else [2, 3]
        ls_lim = (np.log(self.min_sigma_px), np.log(max(h, w)))
        problem = _GaussianProblem(self, data, i_ls, ls_lim)
        # A lightly damped (lambda <= 1) step shorter than tol_px means the minimum is that close, accepted
        # or not (at the minimum the cost change is rounding noise); heavy damping alone also shortens steps.
        settings = LMSettings(max_iter=self.max_iter, step_tol=self.tol_px, step_tol_max_lambda=1.0, lam_max=1e12)
        result = levenberg_marquardt(problem, q, self._cost(data, self._expand(q)), settings)
        q = result.theta
        converged, active = result.status == CONVERGED, result.status == MAX_ITER

        p = self._expand(q)
        xy = p[:, :2].copy()
        inside = (xy[:, 0] >= -0.5) & (xy[:, 0] <= w - 0.5) & (xy[:, 1] >= -0.5) & (xy[:, 1] <= h - 0.5)
        good = np.isfinite(p).all(axis=1) & (p[:, 4] > 0) & inside & (converged | active)
        flags = np.where(good, Flag.OK, Flag.FALLBACK).astype(np.uint8)
        flags[good & active] |= np.uint8(Flag.NOT_CONVERGED)
        xy[~good] = centre[~good]

        sigma = np.full((n, 2), np.inf)
        if good.any():
            jtj, _, ss = self._normal_equations(data[good], p[good])
            dof = max(h * w - jtj.shape[1], 1)
            with np.errstate(invalid="ignore", divide="ignore"):
                cov = np.linalg.pinv(jtj)
                var = np.diagonal(cov, axis1=1, axis2=2)[:, :2] * (ss / dof)[:, None]
            sigma[good] = np.where(np.isfinite(var) & (var >= 0), np.sqrt(np.abs(var)), np.inf)
        p = p.copy()
        p[~good] = np.nan
        p[~good, :2] = xy[~good]
        return xy, sigma, flags, p


class _GaussianProblem:
    """The least-squares problems of :meth:`GaussianFit._fit` for :func:`estimator.lm.levenberg_marquardt`:
    each step scaled so the centre moves at most ``max_step_px`` and ``log s`` at most 0.5, ``log s``
    clipped to its limits; the move that decides convergence is the centre's."""

    def __init__(self, fit: GaussianFit, data: np.ndarray, i_ls: list[int], ls_lim: tuple[float, float]) -> None:
        self.fit, self.data, self.i_ls, self.ls_lim = fit, data, i_ls, ls_lim

    def normal(self, idx: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        jtj, jtr, _ = self.fit._normal_equations(self.data[idx], self.fit._expand(q))
        return jtj, jtr

    def propose(self, idx: np.ndarray, q: np.ndarray, step: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        move = np.hypot(step[:, 0], step[:, 1])
        scale = np.minimum(1.0, self.fit.max_step_px / np.maximum(move, 1e-300))
        scale = np.minimum(scale, 0.5 / np.maximum(np.abs(step[:, self.i_ls]).max(axis=1), 1e-300))
        trial = q + step * scale[:, None]
        trial[:, self.i_ls] = np.clip(trial[:, self.i_ls], *self.ls_lim)
        return trial, move * scale

    def cost(self, idx: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, None]:
        return self.fit._cost(self.data[idx], self.fit._expand(q)), None
