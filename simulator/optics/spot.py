"""The spot model: Fraunhofer intensity of a Gaussian-apodized, Seidel-aberrated pupil, evaluated by a
matrix Fourier transform (MFT) in Dr.Jit directly on the detector's sub-pixel grid and binned to pixels.

Physics (docs/conventions.md): the image field at window position ``x`` (pixels, relative to the paraxial point) is

    U(x) = integral E(rho) exp(-i pi rho . x / p) d^2 rho,

with ``p`` the pixels per lambda f / D (D = 2R).  ``+S5`` moves the spot towards ``+x`` by ``S5 p / pi``
pixels.  The intensity ``|U|^2 / ((2 p)^2 integral |E|^2)`` integrates to one over the whole plane, so a
window holds its energy fraction.

Algorithm: the pupil sum is separable in its kernel, ``U = K_y E K_x^T`` with
``K_x[j, m] = exp(-i pi u_m (X_j - c_x) / p)`` built per spot at the sub-pixel nodes ``X_j``; each spot
costs four real (N x N)(N x Wq) and four (Wq x N)(N x Wq) products, batched with ``dr.matmul``.  The
pixel integral is the node-weighted sum of each pixel's ``q x q`` nodes (``SpotModel._bin``).  Everything between the
inputs and the intensity is Dr.Jit, hence differentiable (forward mode is used for the Jacobian).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..backend import drjit_llvm
from .numerics import PUPIL_LADDER, Numerics
from .pupil import AliasCheck, make_pupil_grid, seidel_coefficients, subpixel_nodes

__all__ = ["SpotModel", "SamplingError"]


class SamplingError(ValueError):
    """The pupil sampling cannot represent the requested spots without aliasing."""


def _finite_array(name: str, value, shape_tail: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == len(shape_tail):
        arr = arr[None]
    if arr.ndim != len(shape_tail) + 1 or arr.shape[1:] != shape_tail:
        raise ValueError(f"{name} must have shape (B, {', '.join(map(str, shape_tail))}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (allowed range: any finite real), got NaN or inf")
    return arr


class SpotModel:
    """Pixel-integrated spot windows from the wave-optics model.

    Parameters
    ----------
    pixels_per_lambda_f_over_d : float
        p, detector pixels per lambda f / D (D = 2R, the pupil diameter).  In (0.05, 100].
    w0_over_r : float
        Gaussian beam radius at the pupil (1/e amplitude) over the pupil radius R.  In (0.01, 100].
    window : int
        Window size in pixels (4 to 512).
    stop : bool
        Hard aperture stop at rho = 1 (truncation of the Gaussian).
    numerics : Numerics
        Pupil samples, sub-pixel rule and precision.

    Notes
    -----
    Call as ``model(seidel, centres, azimuth_rad=None)``: ``seidel`` (B, 5) in radians
    ``[S1 spherical, S2 coma, S3 astigmatism, S4 defocus, S5 tilt]``, ``centres`` (B, 2) the paraxial
    image points ``(x, y)`` in window pixels (x = column, y = row, pixel centres at integers), and
    ``azimuth_rad`` (B,) the field azimuth that rotates the aberration frame (``t = 0`` along it).
    Returns float64 (B, window, window), indexed ``[b, row, column]``.

    With ``numerics.dtype == "float32"`` the Dr.Jit evaluation runs in single precision: the
    positions enter only through phases of at most ``pi * extent * window / p`` radians, whose float32
    rounding (~1e-7 relative) moves the spot by far less than 1e-4 px; the benchmark measures it.
    """

    def __init__(self, pixels_per_lambda_f_over_d: float, w0_over_r: float, window: int = 32,
                 stop: bool = False, numerics: Numerics | None = None) -> None:
        p = float(pixels_per_lambda_f_over_d)
        if not (math.isfinite(p) and 0.05 < p <= 100.0):
            raise ValueError(f"pixels_per_lambda_f_over_d must be in (0.05, 100], got {pixels_per_lambda_f_over_d!r}")
        a = float(w0_over_r)
        if not (math.isfinite(a) and 0.01 < a <= 100.0):
            raise ValueError(f"w0_over_r must be in (0.01, 100], got {w0_over_r!r}")
        if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or not 4 <= window <= 512:
            raise ValueError(f"window must be an integer in [4, 512] pixels, got {window!r}")
        self.p = p
        self.w0_over_r = a
        self.window = int(window)
        self.stop = bool(stop)
        requested = numerics if numerics is not None else Numerics()
        #: The numerics asked for (``pupil_samples`` may be ``"auto"``); ``numerics`` are those in use.
        self.requested_numerics = requested
        #: Whether the model picks its pupil grid from :data:`PUPIL_LADDER` (``pupil_samples="auto"``).
        self.auto_sampling = requested.pupil_samples == "auto"
        self._dr_module = drjit_llvm()
        import drjit as dr

        self._dr = dr
        self._T = self._dr_module.TensorXf if requested.dtype == "float32" else self._dr_module.TensorXf64
        self._k = math.pi / p
        self._states: dict[int, dict] = {}
        if not self.auto_sampling:
            self._activate(requested.pupil_samples)
            return
        for n in PUPIL_LADDER:
            try:
                self._activate(n)
                return
            except SamplingError as err:
                last = err
        raise SamplingError(f"pupil_samples='auto': no grid of the ladder {PUPIL_LADDER} covers the window "
                            f"(largest tried N={PUPIL_LADDER[-1]}): {last}")

    @property
    def pupil_samples(self) -> int:
        """The pupil grid in use (with ``pupil_samples="auto"`` the one chosen so far)."""
        return self.numerics.pupil_samples

    def __repr__(self) -> str:
        n = f"'auto' -> {self.pupil_samples}" if self.auto_sampling else str(self.pupil_samples)
        return (f"SpotModel(pixels_per_lambda_f_over_d={self.p:g}, w0_over_r={self.w0_over_r:g}, "
                f"window={self.window}, stop={self.stop}, pupil_samples={n}, subpixel={self.numerics.subpixel}, "
                f"dtype={self.numerics.dtype!r})")

    def _activate(self, n: int) -> None:
        """Use the ``n``-sample pupil grid: build its state once (grid, Dr.Jit tensors, alias check; the
        kernels of each size compile once), raise :class:`SamplingError` if it cannot hold the window."""
        self.__dict__.update(self._state(n))

    def _state(self, n: int) -> dict:
        if n not in self._states:
            nm = self.requested_numerics
            self._states[n] = self._build(nm if nm.pupil_samples == n else dataclasses.replace(nm, pupil_samples=n))
        return self._states[n]

    def _build(self, nm: Numerics) -> dict:
        p, a = self.p, self.w0_over_r
        grid = make_pupil_grid(nm.pupil_samples, a, self.stop, nm.tail_amplitude)
        alias_period_px = 2.0 * p / grid.step
        if self.window + 4.0 * p > alias_period_px:
            raise SamplingError(
                f"window of {self.window} px exceeds the alias-free field of view: the pupil sampling "
                f"(N={nm.pupil_samples}, extent {grid.extent:.3f} R) repeats the image every "
                f"{alias_period_px:.1f} px and needs window + 4p <= that; raise pupil_samples to at "
                f"least {math.ceil(nm.pupil_samples * (self.window + 4 * p) / alias_period_px)}"
            )
        nodes, weights = subpixel_nodes(nm.subpixel, nm.subpixel_rule)
        sample_x = (np.arange(self.window)[:, None] + nodes[None, :]).ravel()
        T = self._T
        np_dtype = np.float32 if nm.dtype == "float32" else np.float64
        n = nm.pupil_samples
        # Fresh contiguous copies: Dr.Jit then owns aligned memory and the kernels are cached.
        return {
            "numerics": nm, "grid": grid, "alias_period_px": alias_period_px, "_sample_x": sample_x,
            "_basis": T(np.ascontiguousarray(grid.basis.reshape(8, n * n), dtype=np_dtype)),
            "_amp": T(np.ascontiguousarray(grid.amplitude.reshape(1, n * n), dtype=np_dtype)),
            "_coords": T(np.ascontiguousarray(grid.coords[None, None, :], dtype=np_dtype)),
            "_samples": T(np.ascontiguousarray(sample_x[None, :], dtype=np_dtype)),
            "_node_weights": [float(v) for v in weights.astype(np_dtype)],
            "_alias_check": AliasCheck(grid, tensor=T),
            # Image normalisation |U|^2 / ((2p)^2 int |E|^2) with U's Riemann weight step^2 folded in.
            "_norm": grid.step ** 4 / ((2.0 * p) ** 2 * grid.energy),
        }

    # ------------------------------------------------------------------------------------------
    @classmethod
    def from_optics(cls, wavelength_nm: float, focal_length_mm: float, pupil_radius_mm: float,
                    beam_radius_mm: float, pitch_um: float, **kwargs) -> "SpotModel":
        """Build the model from physical quantities: ``p = lambda f / (2 R pitch)``, ``w0 / R``."""
        for name, val in (("wavelength_nm", wavelength_nm), ("focal_length_mm", focal_length_mm),
                          ("pupil_radius_mm", pupil_radius_mm), ("beam_radius_mm", beam_radius_mm),
                          ("pitch_um", pitch_um)):
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise ValueError(f"{name} must be a finite positive number, got {val!r}")
        p = (wavelength_nm * 1e-6) * focal_length_mm / (2.0 * pupil_radius_mm) / (pitch_um * 1e-3)
        return cls(p, beam_radius_mm / pupil_radius_mm, **kwargs)

    @property
    def diffraction_radius_px(self) -> float:
        """1/e^2 intensity radius of the unaberrated, untruncated Gaussian focal spot: ``2 p / (pi a)``."""
        return 2.0 * self.p / (math.pi * self.w0_over_r)

    # ------------------------------------------------------------------------------------------
    def _prepare(self, seidel, centres, azimuth_rad):
        seidel = _finite_array("seidel", seidel, (5,))
        centres = _finite_array("centres", centres, (2,))
        if centres.shape[0] != seidel.shape[0]:
            raise ValueError(f"seidel and centres must have the same batch size, got {seidel.shape[0]} "
                             f"and {centres.shape[0]}")
        if azimuth_rad is None:
            azimuth = np.zeros(seidel.shape[0])
        else:
            azimuth = np.broadcast_to(np.asarray(azimuth_rad, dtype=np.float64), (seidel.shape[0],))
            if not np.all(np.isfinite(azimuth)):
                raise ValueError("azimuth_rad must be finite (allowed range: any finite angle in radians)")
        coeffs = seidel_coefficients(seidel, azimuth)
        return coeffs, centres

    def check_sampling(self, seidel, centres, azimuth_rad=None) -> np.ndarray:
        """Return each spot's aliasing energy fraction (B,); raise :class:`SamplingError` above tolerance."""
        coeffs, centres = self._prepare(seidel, centres, azimuth_rad)
        return self._check_sampling(coeffs, centres, seidel)

    def _intensity(self, coeffs_t, cx_t, cy_t):
        """Dr.Jit core: basis weights (B, 8), centres (B,), (B,) -> samples intensity (B, Wq, Wq)."""
        dr, T = self._dr, self._T
        b = coeffs_t.shape[0]
        n = self.numerics.pupil_samples
        phase = dr.matmul(coeffs_t, self._basis)                      # (B, N*N)
        s, c = dr.sincos(phase)
        e_re = dr.reshape(T, self._amp * c, (b, n, n))                # [b, v, u]
        e_im = dr.reshape(T, self._amp * s, (b, n, n))
        arg_x = (self._k * (self._samples - cx_t[:, None]))[:, :, None] * self._coords   # (B, Wq, N)
        arg_y = (self._k * (self._samples - cy_t[:, None]))[:, :, None] * self._coords
        sx, cxk = dr.sincos(arg_x)
        sy, cyk = dr.sincos(arg_y)
        # T = E Kx^T with Kx = Cx - i Sx
        t_re = dr.matmul(e_re, cxk, Bt=True) + dr.matmul(e_im, sx, Bt=True)
        t_im = dr.matmul(e_im, cxk, Bt=True) - dr.matmul(e_re, sx, Bt=True)
        # U = Ky T with Ky = Cy - i Sy
        u_re = dr.matmul(cyk, t_re) + dr.matmul(sy, t_im)
        u_im = dr.matmul(cyk, t_im) - dr.matmul(sy, t_re)
        return (u_re * u_re + u_im * u_im) * self._norm

    def _bin(self, samples):
        """Pixel integral of the node samples (B, Wq, Wq) -> (B, W, W): the node-weighted sum of each
        pixel's ``q x q`` nodes, rows first, one fused multiply-add per node in order.  These are the
        nonzero terms, in the same order, of the banded product ``Bq S Bq^T`` with the (W, Wq)
        node-weight matrix it replaced, without the products by zero: the same pixels bit for bit
        (compared at q = 1-4 when it replaced them; the q = 2 case is a test)."""
        dr, q, w = self._dr, self.numerics.subpixel, self._node_weights

        def node_sum(node):                       # sum over a of w[a] * node(a), accumulated in order
            acc = w[0] * node(0)
            for a in range(1, q):
                acc = dr.fma(w[a], node(a), acc)
            return acc

        rows = node_sum(lambda a: samples[:, a::q, :])
        return node_sum(lambda a: rows[:, :, a::q])

    def _chunks(self, n: int):
        step = self.numerics.batch_size
        for lo in range(0, n, step):
            yield slice(lo, min(n, lo + step))

    def _to_dr(self, arr: np.ndarray):
        dt = np.float32 if self.numerics.dtype == "float32" else np.float64
        return self._T(np.ascontiguousarray(arr, dtype=dt))

    def __call__(self, seidel, centres, azimuth_rad=None) -> np.ndarray:
        """Pixel-integrated intensity windows, float64 (B, window, window); see the class notes."""
        coeffs, centres = self._prepare(seidel, centres, azimuth_rad)
        out = np.empty((coeffs.shape[0], self.window, self.window))
        if coeffs.shape[0] == 0:
            return out
        self._check_sampling(coeffs, centres, seidel)
        for sl in self._chunks(coeffs.shape[0]):
            pix = self._bin(self._intensity(self._to_dr(coeffs[sl]), self._to_dr(centres[sl, 0]),
                                            self._to_dr(centres[sl, 1])))
            out[sl] = np.asarray(pix, dtype=np.float64)
        return out

    def _check_sampling(self, coeffs: np.ndarray, centres: np.ndarray, seidel=None) -> np.ndarray:
        if coeffs.shape[0] == 0:
            return np.empty(0)
        frac = self._alias_check(coeffs, centres, self.window, self.p)
        worst = int(np.argmax(frac)) if frac.size else 0
        if frac.size and frac[worst] > self.numerics.alias_tolerance:
            if self.auto_sampling:
                return self._escalate(coeffs, centres, seidel, frac)
            raise SamplingError(self._sampling_message(worst, frac[worst], coeffs[worst], centres[worst]))
        return frac

    def _escalate(self, coeffs: np.ndarray, centres: np.ndarray, seidel, frac: np.ndarray) -> np.ndarray:
        """``pupil_samples="auto"``: move to the smallest larger grid of the ladder that samples every spot
        of the call and keep it; none: :class:`SamplingError` naming the prior and the largest grid."""
        n = self.pupil_samples
        for n in (m for m in PUPIL_LADDER if m > self.pupil_samples):
            frac = self._state(n)["_alias_check"](coeffs, centres, self.window, self.p)
            if frac.max() <= self.numerics.alias_tolerance:
                self._activate(n)
                return frac
        worst = int(np.argmax(frac))
        prior = "" if seidel is None else f"Seidel {np.array2string(np.asarray(seidel)[worst], precision=4)} rad, "
        raise SamplingError(
            f"pupil_samples='auto': no grid of the ladder {PUPIL_LADDER} can represent spot {worst} ({prior}"
            f"centre ({centres[worst, 0]:.6g}, {centres[worst, 1]:.6g}) px): at the largest tried, N={n}, "
            f"{frac[worst]:.2e} of its pupil energy would alias into the {self.window} px window (tolerance "
            f"{self.numerics.alias_tolerance:.1e}); reduce the aberrations or give an explicit larger pupil_samples")

    def _sampling_message(self, k: int, fraction: float, coeffs: np.ndarray, centre: np.ndarray) -> str:
        """Why spot ``k`` aliases, naming what to change: its centre far outside the window, or the phase."""
        head = (f"pupil sampling N={self.numerics.pupil_samples} (extent {self.grid.extent:.3f} R) cannot "
                f"represent spot {k}: {fraction:.2e} of its pupil energy would alias into the {self.window} px "
                f"window (tolerance {self.numerics.alias_tolerance:.1e})")
        lo, hi = -0.5, self.window - 0.5
        outside = float(np.max(np.maximum(lo - centre, centre - hi)))
        if outside > 0:
            return (f"{head}: its centre ({centre[0]:.6g}, {centre[1]:.6g}) px lies {outside:.3g} px outside the "
                    f"window, and the sampled pupil repeats the image every {self.alias_period_px:.1f} px; give a "
                    "centre inside or near the window (window coordinates, pixel [0, 0] at (0, 0))"
                    + (" or reduce the aberrations" if np.any(coeffs != 0) else ""))
        return f"{head}; raise pupil_samples or reduce the aberrations"

    def jacobian(self, seidel, centres, azimuth_rad=None, wrt: tuple[str, ...] = ("x", "y")) -> np.ndarray:
        """Derivatives of the pixel-integrated intensity, float64 (B, len(wrt), window, window).

        ``wrt`` names parameters among ``"x", "y"`` (the paraxial centre, per pixel) and ``"S1"`` ..
        ``"S5"`` (per radian).  Computed by Dr.Jit forward-mode automatic differentiation, one pass
        per parameter.
        """
        valid = ("x", "y", "S1", "S2", "S3", "S4", "S5")
        for name in wrt:
            if name not in valid:
                raise ValueError(f"wrt entries must be among {valid}, got {name!r}")
        seidel_a = _finite_array("seidel", seidel, (5,))
        coeffs, centres = self._prepare(seidel_a, centres, azimuth_rad)
        if coeffs.shape[0] == 0:
            return np.empty((0, len(wrt), self.window, self.window))
        self._check_sampling(coeffs, centres, seidel_a)
        azimuth = np.zeros(seidel_a.shape[0]) if azimuth_rad is None else np.broadcast_to(
            np.asarray(azimuth_rad, dtype=np.float64), (seidel_a.shape[0],))
        dr = self._dr
        out = np.empty((coeffs.shape[0], len(wrt), self.window, self.window))
        for sl in self._chunks(coeffs.shape[0]):
            for k, name in enumerate(wrt):
                s_t = self._to_dr(seidel_a[sl])
                cx_t = self._to_dr(centres[sl, 0])
                cy_t = self._to_dr(centres[sl, 1])
                target = {"x": cx_t, "y": cy_t}.get(name, s_t)
                dr.enable_grad(target)
                coeffs_t = self._coeffs_dr(s_t, azimuth[sl])
                pix = self._bin(self._intensity(coeffs_t, cx_t, cy_t))
                if name in ("x", "y"):
                    dr.forward_from(target)
                else:
                    i = int(name[1]) - 1
                    seed = np.zeros(seidel_a[sl].shape)
                    seed[:, i] = 1.0
                    dr.set_grad(target, self._to_dr(seed))
                    dr.forward_to(pix)
                out[sl, k] = np.asarray(dr.grad(pix), dtype=np.float64)
        return out

    def _coeffs_dr(self, s_t, azimuth: np.ndarray):
        """Basis weights (B, 8) as a Dr.Jit expression of the Seidel tensor (so S can carry gradients)."""
        dr, T = self._dr, self._T
        b = s_t.shape[0]
        rot = np.zeros((b, 5, 8))
        rot[:, 0, 0] = 1.0
        rot[:, 1, 1], rot[:, 1, 2] = np.cos(azimuth), np.sin(azimuth)
        rot[:, 2, 3], rot[:, 2, 4] = np.cos(2 * azimuth), np.sin(2 * azimuth)
        rot[:, 3, 5] = 1.0
        rot[:, 4, 6], rot[:, 4, 7] = np.cos(azimuth), np.sin(azimuth)
        out = dr.matmul(s_t[:, None, :], self._to_dr(rot))
        return dr.reshape(T, out, (b, 8))
