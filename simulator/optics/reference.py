"""Independent numpy implementations of the spot model, for tests and benchmarks.

- :func:`mft_windows`: the same matrix Fourier transform as :class:`SpotModel`, in complex128 numpy, with
  the Seidel phase written in polar form (``rho``, ``t``) rather than through the Cartesian basis.
- :func:`fft_intensity`: the zero-padded FFT of the same pupil samples; on a commensurate grid it must
  equal the MFT to round-off.
- :func:`naive_fft_windows`: the paper's approach (one N = 500 zero-padded FFT per spot whose bins are the
  detector pixels, point-sampled, translated by a tilt phase) for the speed comparison.
"""
from __future__ import annotations

import math

import numpy as np

from .pupil import PupilGrid, subpixel_nodes

__all__ = ["seidel_phase_polar", "pupil_field", "mft_windows", "fft_intensity", "naive_fft_windows"]


def seidel_phase_polar(u: np.ndarray, v: np.ndarray, seidel: np.ndarray, azimuth: float = 0.0) -> np.ndarray:
    """Seidel phase (rad) at pupil points (u, v), in polar form with ``t`` from the azimuth direction."""
    rho = np.hypot(u, v)
    t = np.arctan2(v, u) - azimuth
    s1, s2, s3, s4, s5 = seidel
    return (s1 * rho ** 4 + s2 * rho ** 3 * np.cos(t) + s3 * rho ** 2 * np.cos(2 * t) + s4 * rho ** 2
            + s5 * rho * np.cos(t))


def pupil_field(grid: PupilGrid, seidel: np.ndarray, azimuth: float = 0.0) -> np.ndarray:
    """Complex pupil field (N, N) [v, u] on ``grid``."""
    u = grid.coords[None, :]
    v = grid.coords[:, None]
    return grid.amplitude * np.exp(1j * seidel_phase_polar(u, v, np.asarray(seidel, float), azimuth))


def _norm(grid: PupilGrid, p: float) -> float:
    return grid.step ** 4 / ((2.0 * p) ** 2 * grid.energy)


def mft_windows(grid: PupilGrid, p: float, seidel, centres, window: int, subpixel: int,
                rule: str = "gauss-legendre", azimuth=None) -> np.ndarray:
    """Pixel-integrated windows (B, window, window) by a complex128 numpy MFT (batched matmul)."""
    seidel = np.atleast_2d(np.asarray(seidel, float))
    centres = np.atleast_2d(np.asarray(centres, float))
    b = seidel.shape[0]
    azimuth = np.zeros(b) if azimuth is None else np.broadcast_to(np.asarray(azimuth, float), (b,))
    nodes, weights = subpixel_nodes(subpixel, rule)
    xs = (np.arange(window)[:, None] + nodes[None, :]).ravel()
    fields = np.stack([pupil_field(grid, seidel[i], azimuth[i]) for i in range(b)])
    k = math.pi / p
    kx = np.exp(-1j * k * (xs[None, :, None] - centres[:, 0, None, None]) * grid.coords[None, None, :])
    ky = np.exp(-1j * k * (xs[None, :, None] - centres[:, 1, None, None]) * grid.coords[None, None, :])
    field = ky @ fields @ kx.transpose(0, 2, 1)
    inten = (field.real ** 2 + field.imag ** 2) * _norm(grid, p)
    w2 = np.outer(weights, weights)
    return (inten.reshape(b, window, subpixel, window, subpixel) * w2[None, None, :, None, :]).sum(axis=(2, 4))


def fft_intensity(grid: PupilGrid, p: float, seidel, pad_to: int, azimuth: float = 0.0):
    """Point intensity of the zero-padded FFT of the pupil samples.

    Returns ``(intensity, x)``: intensity (M, M) [y, x] at positions ``x`` (M,) in pixels relative to the
    paraxial point, ``x_k = (k - M // 2) * 2 p / (M * step)``, normalised like the spot model.
    """
    n = grid.coords.size
    if pad_to < n:
        raise ValueError(f"pad_to must be >= the pupil samples ({n}), got {pad_to}")
    padded = np.zeros((pad_to, pad_to), complex)
    padded[:n, :n] = pupil_field(grid, np.asarray(seidel, float), azimuth)
    spectrum = np.fft.fftshift(np.fft.fft2(padded))
    x = (np.arange(pad_to) - pad_to // 2) * 2.0 * p / (pad_to * grid.step)
    return (np.abs(spectrum) ** 2) * _norm(grid, p), x


def naive_fft_windows(p: float, w0_over_r: float, seidel, centres, window: int = 32,
                      n_grid: int = 500) -> np.ndarray:
    """The paper's approach: per spot, an ``n_grid`` x ``n_grid`` FFT whose bins are detector pixels.

    The computational grid spans ``L = 2 kappa R`` with ``kappa = p`` so that one FFT bin is one pixel;
    the intensity is point-sampled at pixel centres (no pixel integration), untruncated Gaussian pupil,
    and the sub-pixel position is applied as a tilt phase.  Returns (B, window, window).
    """
    seidel = np.atleast_2d(np.asarray(seidel, float))
    centres = np.atleast_2d(np.asarray(centres, float))
    step = 2.0 * p / n_grid
    coords = (np.arange(n_grid) - n_grid // 2) * step
    u = coords[None, :]
    v = coords[:, None]
    amp = np.exp(-(u * u + v * v) / w0_over_r ** 2)
    norm = step ** 4 / ((2.0 * p) ** 2 * float((amp ** 2).sum()) * step ** 2)
    out = np.empty((seidel.shape[0], window, window))
    for i in range(seidel.shape[0]):
        c0 = np.floor(centres[i]).astype(int)
        frac = centres[i] - c0
        phase = seidel_phase_polar(u, v, seidel[i]) + math.pi / p * (frac[0] * u + frac[1] * v)
        spec = np.fft.fftshift(np.fft.fft2(np.fft.ifftshift(amp * np.exp(1j * phase))))
        inten = np.abs(spec) ** 2 * norm
        r0 = n_grid // 2 - c0[1]
        c0x = n_grid // 2 - c0[0]
        out[i] = inten[r0:r0 + window, c0x:c0x + window]
    return out
