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

:class:`GridForward` (the MLE's default) goes one step further: each spot's intensity is computed once on
a fine grid around its position, and every later window is a separable interpolation of that grid, two
small products per spot instead of two MFT stages (class notes).
"""
from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from simulator.optics.pupil import seidel_coefficients

__all__ = ["FullForward", "ShiftForward", "GridForward", "grid_oversampling"]


def _pupil_field(phase: np.ndarray, amplitude: np.ndarray, ctype: Any) -> np.ndarray:
    """``amplitude exp(i phase)`` in ``ctype`` (complex64 or complex128): the float64 phase is rounded to
    the matching real precision first, then one sine and one cosine per sample."""
    phase = phase.astype(np.float32 if ctype == np.complex64 else np.float64)
    field = np.empty(phase.shape, dtype=ctype)
    np.cos(phase, out=field.real)
    np.sin(phase, out=field.imag)
    field *= amplitude
    return field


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
        return _pupil_field((self._coeffs[i] @ self._basis).reshape(-1, n, n), self._amp, self.ctype)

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


#: Half-width (samples of the fine grid) and shape parameter of :class:`GridForward`'s Kaiser-windowed
#: sinc; with the fine grid's spacing chosen by :func:`grid_oversampling` they keep the pixels within about
#: 1e-6 of the peak of the spot model's (measured over the data set's range, ``tests/estimator/test_forward.py``).
KERNEL_HALF_WIDTH, KERNEL_BETA = 8, 16.0
#: Highest frequency of the fine grid's samples, cycles per sample, at which the unaberrated optical
#: transfer function still exceeds :data:`OTF_FLOOR` of its peak (:func:`grid_oversampling`).
MAX_CYCLES_PER_SAMPLE, OTF_FLOOR = 0.4, 1e-6
#: Fractions of a fine-grid sample at which :class:`GridForward` tabulates its pixel filters.
FILTER_PHASES = 4096


def _kaiser_sinc(z: np.ndarray, half_width: float, beta: float) -> tuple[np.ndarray, np.ndarray]:
    """The Kaiser-windowed sinc ``sinc(z) I0(beta sqrt(1 - (z/R)^2)) / I0(beta)`` (0 for ``|z| >= R``) and
    its derivative in ``z``."""
    from scipy.special import i0, i1

    inside = np.abs(z) < half_width
    root = np.sqrt(np.clip(1.0 - (z / half_width) ** 2, 0.0, None))
    window = np.where(inside, i0(beta * root) / i0(beta), 0.0)
    # d window / dz = -beta^2 z (I1(x) / x) / (R^2 I0(beta)), x = beta sqrt(1 - (z/R)^2); I1(x)/x -> 1/2 at 0.
    x = beta * root
    i1_over_x = np.where(x > 1e-8, i1(x) / np.where(x > 1e-8, x, 1.0), 0.5)
    dwindow = np.where(inside, -beta * beta * z * i1_over_x / (half_width ** 2 * i0(beta)), 0.0)
    sinc = np.sinc(z)
    small = np.abs(z) < 1e-8
    dsinc = np.where(small, 0.0, (np.cos(math.pi * z) - sinc) / np.where(small, 1.0, z))
    return sinc * window, dsinc * window + sinc * dwindow


def grid_oversampling(model: Any) -> int:
    """Fine-grid samples per pixel for :class:`GridForward`: the smallest integer ``r >= 2`` for which the
    highest spatial frequency of the spot's intensity, where the unaberrated optical transfer function
    (the autocorrelation of the pupil amplitude) still exceeds :data:`OTF_FLOOR` of its peak, is at most
    :data:`MAX_CYCLES_PER_SAMPLE` cycles per sample. Aberrations only lower the transfer function's
    modulus, so the rule holds for every prior. The data set's optics (p = 1.5, w0/R = 0.4): 0.70 cycles
    per pixel, ``r = 2``. Computed once per optics and pupil grid."""
    nm = model.numerics
    return _oversampling(model.p, model.w0_over_r, model.stop, nm.pupil_samples, nm.tail_amplitude)


@functools.lru_cache(maxsize=32)
def _oversampling(p: float, w0_over_r: float, stop: bool, n: int, tail: float) -> int:
    from simulator.optics.pupil import make_pupil_grid

    grid = make_pupil_grid(n, w0_over_r, stop, tail)
    amp = np.abs(grid.amplitude)
    total = float((amp * amp).sum())
    top = 0
    for k in range(1, amp.shape[1]):
        if float((amp[:, :-k] * amp[:, k:]).sum()) < OTF_FLOOR * total:
            break
        top = k
    f_eff = (top + 1) * grid.step / (2.0 * p)                   # cycles per pixel
    return max(2, math.ceil(f_eff / MAX_CYCLES_PER_SAMPLE - 1e-9))


@functools.lru_cache(maxsize=16)
def _grid_geometry(p: float, w0_over_r: float, stop: bool, n: int, tail: float, r: int, wf: int,
                   dtype: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:class:`GridForward`'s fixed arrays for one pupil grid (the spot model's, rebuilt from its
    parameters): the kernel ``K_h`` ``(wf, N)``, the phase basis with the two ramps ``u`` and ``v`` appended
    ``(10, N * N)`` (their weights are ``k`` times the shift) and the amplitude ``(N, N)`` in ``dtype``
    (the numerics' precision); made once per grid and size."""
    from simulator.optics.pupil import make_pupil_grid

    grid = make_pupil_grid(n, w0_over_r, stop, tail)
    u = grid.coords
    ctype = np.complex64 if dtype == "float32" else np.complex128
    kh = np.exp(-1j * (math.pi / p) * (np.arange(wf) / r)[:, None] * u[None, :]).astype(ctype)
    ramps = np.stack([np.broadcast_to(u[None, :], (n, n)).ravel(), np.broadcast_to(u[:, None], (n, n)).ravel()])
    basis = np.concatenate([grid.basis.reshape(8, n * n), ramps])
    return kh, basis, grid.amplitude.astype(dtype)


@functools.lru_cache(maxsize=16)
def _filter_table(r: int, k_lo: int, k_hi: int, q: int, rule: str) -> tuple[np.ndarray, np.ndarray]:
    """:class:`GridForward`'s pixel filter and its derivative in the sample fraction ``phi`` at
    ``FILTER_PHASES + 1`` fractions in [0, 1], ``(P + 1, T)`` each: the sub-pixel rule's ``q`` nodes
    (spacing ``1 / r`` px samples) through the kernel, taps ``k_lo .. k_hi``."""
    from simulator.optics.pupil import subpixel_nodes

    nodes, weights = subpixel_nodes(q, rule)
    phi = np.linspace(0.0, 1.0, FILTER_PHASES + 1)
    z = phi[:, None, None] + nodes[:, None] * r - np.arange(k_lo, k_hi + 1)
    kern, dkern = _kaiser_sinc(z, KERNEL_HALF_WIDTH, KERNEL_BETA)
    return (weights[:, None] * kern).sum(axis=1), (weights[:, None] * dkern).sum(axis=1)


class GridForward:
    """The spot model's pixels for ``B`` spots at fixed priors from each spot's intensity sampled once on a
    fine grid; any shift is then a separable interpolation (same interface as :class:`FullForward`).

    Per spot the intensity ``I(s)`` (``s`` the window position relative to the paraxial point) is computed
    once, by the same matrix Fourier transform as :class:`ShiftForward`, on a square grid of spacing
    ``1 / r`` px (``r`` from :func:`grid_oversampling`) that covers every pixel of the window for positions
    within ``reach_px`` of the point the grid was built around. A pixel is the spot model's sub-pixel rule
    applied to ``I`` interpolated by a Kaiser-windowed sinc (:data:`KERNEL_HALF_WIDTH`, :data:`KERNEL_BETA`),
    which folds into one filter of ``T`` taps per axis whose weights depend only on the position's fraction
    of a sample (tabulated, :data:`FILTER_PHASES`); so the window is ``F_y^T G F_x`` with ``G`` an
    ``(L, L)`` block of the grid and ``F`` banded ``(L, W)`` matrices (``L = r (W - 1) + T``): two small
    products per spot, and the ``(x, y)`` Jacobian uses the filters' derivatives. A position farther than
    ``reach_px`` from its grid's centre rebuilds that spot's grid around it. The intensity is
    band-limited, so the interpolation is exact but for the kernel's truncation: within about 1e-6 of the
    peak and 1e-6 px in centroid of the spot model over the data set's range (float32 numerics, whose own
    rounding is of that order).

    Precision: the grid and the products are float32 for float32 numerics (the spot model's own precision,
    1e-7 of the peak), float64 otherwise; the filter weights are float64; the output is float64.
    Memory: about ``4 (wf^2 + 2 L W)`` bytes per spot in float32 (~60 kB for the data set's optics); the
    caller bounds the batch (``MaximumLikelihood`` fits ``batch_size`` spots at a time).
    """

    def __init__(self, model: Any, seidel: np.ndarray, azimuth_rad: np.ndarray, reach_px: float = 5.0) -> None:
        from simulator.optics.pupil import subpixel_nodes

        nm = model.numerics
        self.real = np.float32 if nm.dtype == "float32" else np.float64
        self.ctype = np.complex64 if nm.dtype == "float32" else np.complex128
        self.r = grid_oversampling(model)
        self.window = w = model.window
        self.nodes, self.node_weights = subpixel_nodes(nm.subpixel, nm.subpixel_rule)
        half = KERNEL_HALF_WIDTH
        self.k_lo = math.floor(self.nodes.min() * self.r - half) + 1
        self.k_hi = math.ceil(self.nodes.max() * self.r + half + 1) - 1
        self.taps = self.k_hi - self.k_lo + 1
        self.span = self.r * (w - 1) + self.taps                           # L: block rows and columns
        self.reach = float(reach_px)
        self.wf = int(round(2 * self.reach * self.r)) + self.span + 2      # fine samples per axis
        self.k = math.pi / model.p
        self.norm = model._norm
        self.kh, self._basis, self._amp = _grid_geometry(model.p, model.w0_over_r, model.stop, nm.pupil_samples,
                                                         nm.tail_amplitude, self.r, self.wf, nm.dtype)
        self._coeffs = seidel_coefficients(np.asarray(seidel, dtype=np.float64),
                                           np.asarray(azimuth_rad, dtype=np.float64))
        b = self._coeffs.shape[0]
        self.centre = np.full((b, 2), np.nan)
        self.s0 = np.zeros((b, 2))
        self.grids = np.empty((b, self.wf, self.wf), dtype=self.real)
        self.builds = 0                                                    # spots' grids built so far
        self._u = np.arange(w)
        self._table = _filter_table(self.r, self.k_lo, self.k_hi, nm.subpixel, nm.subpixel_rule)

    # ------------------------------------------------------------------------------------------
    def _build(self, i: np.ndarray, centre: np.ndarray) -> None:
        """Sample the intensity of spots ``i`` on grids covering positions within ``reach`` of ``centre``.

        The grid's offset enters as a phase ramp over the pupil, added to the prior's phase before one
        sine and cosine per pupil sample (float64 phase, then the numerics' precision); then
        ``U = K_h E K_h^T`` as two BLAS products (the kernel ``K_h[m, a] = exp(-i k m u_a / r)``) and
        ``I = |U|^2``, normalised as the spot model's."""
        s0 = -(centre + self.reach) + (self.k_lo - 1) / self.r            # first sample, relative coordinate
        n, wf = self._amp.shape[0], self.wf
        for lo in range(0, len(i), 32):
            j, c = i[lo:lo + 32], -s0[lo:lo + 32]
            nb = len(j)
            phase = np.concatenate([self._coeffs[j], c * self.k], axis=1) @ self._basis   # (nb, N * N)
            field = _pupil_field(phase.reshape(nb, n, n), self._amp, self.ctype)
            t = (field.reshape(nb * n, n) @ self.kh.T).reshape(nb, n, wf)                # [b, v, column]
            u = (t.transpose(0, 2, 1).reshape(nb * wf, n) @ self.kh.T).reshape(nb, wf, wf)
            u = u.transpose(0, 2, 1)                                                     # [b, row, column]
            self.grids[j] = (u.real ** 2 + u.imag ** 2) * self.norm
        self.centre[i], self.s0[i] = centre, s0
        self.builds += len(i)

    def place(self, idx: np.ndarray, centres: np.ndarray) -> None:
        """Build the grids of spots ``idx`` around ``centres`` (n, 2) window px: later positions within
        ``reach_px`` of a centre use its grid. Without it a spot's grid is built around the first position
        asked for; placing grids on fixed centres makes each pixel value a function of the prior and the
        centre alone, whatever else the call holds."""
        self._build(np.asarray(idx), np.asarray(centres, dtype=np.float64))

    def _ensure(self, idx: np.ndarray, xy: np.ndarray) -> None:
        far = ~(np.abs(xy - self.centre[idx]) <= self.reach).all(axis=1)
        if far.any():
            self._build(idx[far], xy[far])

    def _filters(self, xy: np.ndarray, s0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per axis (x, y) of positions ``xy`` (n, 2) on grids starting at ``s0`` (n, 2): the first block
        sample ``(n, 2)`` int, the pixel filter ``(n, 2, T)`` and its derivative in the position, linearly
        interpolated in the table of :func:`_filter_table` (error about ``(pi / P)^2 / 8`` of a tap, 1e-7)."""
        c = (-xy - s0) * self.r
        ci = np.floor(c)
        pos = (c - ci) * FILTER_PHASES
        j = np.minimum(pos.astype(np.int64), FILTER_PHASES - 1)
        w = (pos - j)[:, :, None]
        tab, dtab = self._table
        f = (1.0 - w) * tab[j] + w * tab[j + 1]
        df = (1.0 - w) * dtab[j] + w * dtab[j + 1]
        return ci.astype(np.int64) + self.k_lo, f, -self.r * df

    def _banded_t(self, f: np.ndarray) -> np.ndarray:
        """``(n, W, L)`` C-contiguous matrices ``F^T[u, r u + t] = f[t]`` (the y pass), with ``f`` ``(n, T)``."""
        n, w, span = f.shape[0], self.window, self.span
        out = np.zeros((n, w, span), dtype=self.real)
        st = out.strides
        taps = np.lib.stride_tricks.as_strided(out, (n, w, self.taps), (st[0], st[1] + self.r * st[2], st[2]))
        taps[...] = f[:, None, :]
        return out

    def _banded(self, *filters: np.ndarray) -> np.ndarray:
        """``(n, L, k W)`` C-contiguous matrices ``[F_1, ..., F_k]`` with ``F_i[r u + t, u] = f_i[t]`` (the x
        pass), one ``(n, T)`` filter per block of ``W`` columns."""
        n, w, span = filters[0].shape[0], self.window, self.span
        cols = len(filters) * w
        out = np.zeros((n, span, cols), dtype=self.real)
        st = out.strides
        for i, f in enumerate(filters):
            taps = np.lib.stride_tricks.as_strided(out[:, :, i * w:], (n, w, self.taps),
                                                   (st[0], self.r * st[1] + st[2], st[1]))
            taps[...] = f[:, None, :]
        return out

    def _gather(self, idx: np.ndarray, corner: np.ndarray) -> np.ndarray:
        """The ``(n, L, L)`` blocks of the grids of spots ``idx`` from sample ``(corner[:, 1], corner[:, 0])``."""
        views = np.lib.stride_tricks.sliding_window_view(self.grids, (self.span, self.span), axis=(1, 2))
        return views[idx, corner[:, 1], corner[:, 0]]

    def _rounds(self, idx: np.ndarray, xy: np.ndarray):
        """Masks of the entries of a call to evaluate together, each after its grids are in place: one
        round when every spot is named once (or all its positions lie within reach of one grid); a spot
        named at positions farther apart than a grid's reach gets a grid per round."""
        todo = np.ones(len(idx), dtype=bool)
        while todo.any():
            rest = np.flatnonzero(todo)
            first = rest[np.unique(idx[rest], return_index=True)[1]]
            self._ensure(idx[first], xy[first])
            near = np.zeros(len(idx), dtype=bool)
            near[rest] = (np.abs(xy[rest] - self.centre[idx[rest]]) <= self.reach).all(axis=1)
            near[first] = True
            todo &= ~near
            yield near

    def value(self, idx: np.ndarray, xy: np.ndarray) -> np.ndarray:
        out = np.empty((len(idx), self.window, self.window))
        for sel in self._rounds(idx, xy):
            i = idx[sel]
            corner, f, _ = self._filters(xy[sel], self.s0[i])
            x = self._gather(i, corner) @ self._banded(f[:, 0])
            out[sel] = self._banded_t(f[:, 1]) @ x
        return out

    def stacked(self, idx: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """:meth:`value` and :meth:`jacobian` at once, ``(n, 3, H, W)``: the pixels, d/dx, d/dy (one x pass
        with both filters)."""
        w = self.window
        out = np.empty((len(idx), 3, w, w))
        for sel in self._rounds(idx, xy):
            i = idx[sel]
            corner, f, df = self._filters(xy[sel], self.s0[i])
            x = self._gather(i, corner) @ self._banded(f[:, 0], df[:, 0])              # (n, L, 2W): G [F, dF]
            pix = self._banded_t(f[:, 1]) @ x                                             # (n, W, 2W)
            out[sel, 0], out[sel, 1] = pix[:, :, :w], pix[:, :, w:]
            out[sel, 2] = self._banded_t(df[:, 1]) @ x[:, :, :w]
        return out

    def jacobian(self, idx: np.ndarray, xy: np.ndarray) -> np.ndarray:
        return self.stacked(idx, xy)[:, 1:]
