"""Fit-time forward models of the spot at a fixed prior: only the position, flux and background change.

:class:`ShiftForward` keeps each spot's pupil field ``E = A exp(i Phi)`` (the prior's phase, computed
once) and re-evaluates only the shift. The spot model's matrix Fourier transform ``U = K_y E K_x^T`` has
``K_x[j, m] = exp(-i pi u_m (X_j - c_x) / p)``, which factors into a kernel shared by every spot and a
per-spot phase, ``K0[j, m] diag(exp(i pi u_m c_x / p))``; so

    U = K0 diag(d_y) E diag(d_x) K0^T,    d_x[m] = exp(i pi u_m c_x / p),

two products with one fixed matrix ``K0`` for the whole batch (single BLAS calls, not per-spot
products), and ``dU/dc_x`` multiplies ``d_x`` by ``i pi u / p``. Same grid, nodes and normalisation as
:class:`simulator.optics.SpotModel`, hence the same pixel values up to rounding (complex64 for float32
numerics, complex128 for float64; the kernels and phases are computed in float64 first).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from simulator.optics.pupil import seidel_coefficients

__all__ = ["FullForward", "ShiftForward"]


class FullForward:
    """The spot model itself at each spot's fixed prior and azimuth: ``value(idx, xy)`` (n, H, W) and
    ``jacobian(idx, xy)`` (n, 2, H, W) d/d(x, y) for spots ``idx`` at window positions ``xy`` (n, 2)."""

    def __init__(self, model: Any, seidel: np.ndarray, azimuth_rad: np.ndarray) -> None:
        self.model, self.seidel, self.azimuth = model, seidel, azimuth_rad

    def value(self, idx: np.ndarray, xy: np.ndarray) -> np.ndarray:
        return self.model(self.seidel[idx], xy, self.azimuth[idx])

    def jacobian(self, idx: np.ndarray, xy: np.ndarray) -> np.ndarray:
        return self.model.jacobian(self.seidel[idx], xy, self.azimuth[idx], wrt=("x", "y"))


class ShiftForward:
    """The spot model's pixels for ``B`` spots at fixed priors, re-evaluating only the shift (module notes).

    Same interface as :class:`FullForward`. ``chunk`` spots are evaluated together (memory about
    ``chunk * N^2 * 24`` bytes in complex64); the batch's pupil fields are kept up to ``field_bytes``
    (``N^2 * 8`` bytes per spot in complex64), computed per call beyond. The products of each spot's last evaluation are kept (up
    to ``cache_bytes`` for the batch): the Jacobian at a point just evaluated, as at every accepted trial
    of a fit, then costs one product of each kind less."""

    def __init__(self, model: Any, seidel: np.ndarray, azimuth_rad: np.ndarray, chunk: int = 128,
                 cache_bytes: float = 512e6, field_bytes: float = 512e6) -> None:
        nm = model.numerics
        self.ctype = np.complex64 if nm.dtype == "float32" else np.complex128
        grid = model.grid
        n = grid.coords.size
        self.k = math.pi / model.p
        self.u = grid.coords
        coeffs = seidel_coefficients(np.asarray(seidel, dtype=np.float64), np.asarray(azimuth_rad, dtype=np.float64))
        self._real = np.float32 if self.ctype == np.complex64 else np.float64
        self._coeffs, self._basis, self._amp = coeffs, grid.basis.reshape(8, n * n), grid.amplitude.astype(self._real)
        self.n_spots = coeffs.shape[0]
        # Each spot's pupil field once, unless the batch's fields would exceed field_bytes (then per call).
        keep = self.n_spots * n * n * np.dtype(self.ctype).itemsize <= field_bytes
        self._fields = self._make_field(np.arange(self.n_spots)) if keep else None
        samples = model._sample_x                                                         # (Wq,)
        self.k0 = np.exp(-1j * self.k * samples[:, None] * self.u[None, :]).astype(self.ctype)  # (Wq, N)
        q = nm.subpixel
        from simulator.optics.pupil import subpixel_nodes

        _, weights = subpixel_nodes(q, nm.subpixel_rule)
        w = model.window
        bins = np.zeros((w, w * q))
        for j in range(w):
            bins[j, j * q:(j + 1) * q] = weights
        self.bins = bins
        self.norm = model._norm
        self.window = w
        self.chunk = int(chunk)
        self.cache_bytes = cache_bytes
        self._t = self._u = self._at = None

    def _make_field(self, i: np.ndarray) -> np.ndarray:
        """``A exp(i Phi)`` of spots ``i`` at their priors, (n, N, N) indexed [b, v, u]."""
        n = self._amp.shape[0]
        phase = (self._coeffs[i] @ self._basis).reshape(-1, n, n).astype(self._real)
        field = np.empty(phase.shape, dtype=self.ctype)
        field.real = self._amp * np.cos(phase)
        field.imag = self._amp * np.sin(phase)
        return field

    def field(self, i: np.ndarray) -> np.ndarray:
        return self._make_field(i) if self._fields is None else self._fields[i]

    def _phases(self, c: np.ndarray) -> np.ndarray:
        return np.exp(1j * self.k * c[:, None] * self.u[None, :]).astype(self.ctype)      # (n, N)

    def _stage1(self, e: np.ndarray) -> np.ndarray:
        """``e K0^T`` for ``e`` (n, N, N): (n, N, Wq), one BLAS product for the batch."""
        nb, n, _ = e.shape
        return (e.reshape(nb * n, n) @ self.k0.T).reshape(nb, n, -1)                       # [b, v, j]

    def _stage2(self, t: np.ndarray, dy: np.ndarray) -> np.ndarray:
        """``K0 diag(dy) t`` for ``t`` (n, N, Wq): (n, Wq, Wq) indexed [b, row, column]."""
        nb, n, wq = t.shape
        t = t * dy[:, :, None]
        return (t.transpose(0, 2, 1).reshape(nb * wq, n) @ self.k0.T).reshape(nb, wq, wq).transpose(0, 2, 1)

    def _bin(self, samples: np.ndarray) -> np.ndarray:
        return self.bins @ samples @ self.bins.T

    def _remember(self, i: np.ndarray, c: np.ndarray, t: np.ndarray, u: np.ndarray) -> None:
        # The last evaluation of each spot: the Jacobian at an accepted trial reuses its products.
        if self._t is None:
            b = self.n_spots
            if b * t[0].size * 2 * t.itemsize > self.cache_bytes:
                return
            self._t = np.empty((b,) + t.shape[1:], dtype=self.ctype)
            self._u = np.empty((b,) + u.shape[1:], dtype=self.ctype)
            self._at = np.full((b, 2), np.nan)
        self._t[i], self._u[i], self._at[i] = t, u, c

    def value(self, idx: np.ndarray, xy: np.ndarray) -> np.ndarray:
        out = np.empty((len(idx), self.window, self.window))
        for lo in range(0, len(idx), self.chunk):
            sl = slice(lo, lo + self.chunk)
            i, c = idx[sl], xy[sl]
            t = self._stage1(self.field(i) * self._phases(c[:, 0])[:, None, :])
            u = self._stage2(t, self._phases(c[:, 1]))
            self._remember(i, c, t, u)
            out[sl] = self._bin((u.real ** 2 + u.imag ** 2).astype(np.float64) * self.norm)
        return out

    def jacobian(self, idx: np.ndarray, xy: np.ndarray) -> np.ndarray:
        out = np.empty((len(idx), 2, self.window, self.window))
        iku = (1j * self.k * self.u).astype(self.ctype)
        for lo in range(0, len(idx), self.chunk):
            sl = slice(lo, lo + self.chunk)
            i, c = idx[sl], xy[sl]
            dx, dy = self._phases(c[:, 0]), self._phases(c[:, 1])
            e = self.field(i) * dx[:, None, :]
            if self._t is not None and np.array_equal(self._at[i], c):
                t, u = self._t[i], self._u[i]
            else:
                t = self._stage1(e)
                u = self._stage2(t, dy)
            ux = self._stage2(self._stage1(e * iku[None, None, :]), dy)
            uy = self._stage2(t, dy * iku[None, :])
            for k, du in enumerate((ux, uy)):
                d = 2.0 * (u.real * du.real + u.imag * du.imag)
                out[sl, k] = self._bin(d.astype(np.float64) * self.norm)
        return out
