"""Maximum-likelihood fit of the forward spot model (``mle``), batched Levenberg-Marquardt.

Per spot the fit finds ``theta = (x, y, flux, background)`` (paraxial image point in window px, total
signal e- over the whole plane, background e- per pixel) maximising the shifted-Poisson log-likelihood
(Huang et al. 2013; ``estimator.bound``)

    L(theta) = sum_k c_k log v_k - v_k,   v_k = mu_k + sigma_r^2,   c_k = max(g d_k + sigma_r^2, 0),

with ``mu_k = flux I_k(x, y; S) + background`` from :class:`simulator.optics.SpotModel` at the prior
Seidel vector ``S`` and ``d`` the window in ADU (``g`` e- per ADU). Its score has exactly the covariance of
its Fisher matrix (mean and variance of ``d + sigma_r^2`` are both ``v``), so the fit attains the bound of
:func:`estimator.bound.crlb` asymptotically. Clipping ``c`` at 0 keeps ``L`` concave in ``v``; it touches
a pixel only when read noise falls below ``-sigma_r^2 - mu`` (about 1e-4 of the pixels of the data set).

Algorithm (all spots at once, one Python loop over iterations only):

1. Start (``start="model"``): the background is the median of the window's border pixels; two candidate
   positions, the centre of gravity of the background-subtracted, positive part of the window corrected by
   the model's own CoG offset at the prior (a coma or tilt moves the CoG away from the paraxial point), and
   the peak of its cross-correlation with the model template (shifts up to half the window); the flux is
   the background-subtracted sum over the window's energy fraction. The candidate with the higher
   likelihood starts the fit. ``start`` can restrict it to one of the two or take a classic estimator's
   position instead (:data:`START_POINTS`; ``scripts/bench_mle_speed.py`` compares them).
2. Levenberg-Marquardt on the Fisher-scoring normal equations ``(F + lambda diag F) step = grad L``;
   the position step is capped at ``max_step_px`` per iteration, the flux kept positive and the background
   above ``-sigma_r^2 / 2`` (so every ``v_k > 0``). A trial is accepted when ``L`` does not decrease.
3. A spot stops once an accepted position step is below ``xtol_px`` or the step's predicted gain of ``L``
   is below ``ltol`` (converged), or ``lambda`` exceeds
   1e10 (no ascent direction left at float rounding: converged), or after ``max_iter`` iterations
   (``Flag.NOT_CONVERGED``). A spot whose position leaves the window by more than ``margin_px`` or turns
   non-finite stops with ``Flag.FALLBACK`` and returns its start. A fitted flux below
   ``min_flux_sigma`` times its own bound is ``Flag.NO_SIGNAL`` (the position is not identified; the fit's
   position is kept). A window without signal (:func:`without_signal`: every pixel <= 0 or every pixel
   equal) is not fitted: ``Flag.NO_SIGNAL`` at the window centre with an infinite covariance.
4. Honest flags at the solution: ``Flag.TRUNCATED`` where the fitted spot keeps less than
   ``min_energy_fraction`` of its light inside the window, ``Flag.MISFIT`` where the fit's deviance lies
   more than ``max_misfit_sigma`` of its standard deviations above its degrees of freedom
   (:meth:`MaximumLikelihood.misfit_sigma`).

Cost: within one fit the prior is fixed and only the position, flux and background change, so the
default fit-time model (``forward="grid"``, :class:`estimator.forward.GridForward`) computes each spot's
intensity once on a fine grid (two matrix products per spot) and every later evaluation is a separable
interpolation with its ``(x, y)`` Jacobian (two small products); its pixels lie within about 1e-6 of the
peak of the spot model's. ``forward="shift"`` (:class:`estimator.forward.ShiftForward`: the pupil field
kept, the shift re-evaluated exactly) and ``forward="full"`` (the spot model at every evaluation) are the
references. Each iteration evaluates the model at the trial point (with the grid model, its Jacobian with
it) for the still-active spots only, in float64 numpy arrays whatever the model's Dr.Jit precision;
``batch_size`` spots are fitted together (memory about 100 kB a spot). The iteration itself is
:func:`estimator.lm.levenberg_marquardt` (shared with ``gfit``). The defaults (``forward``, ``ltol``,
``start``, ``batch_size``) come from ``scripts/bench_mle_speed.py`` (``docs/benchmarks/mle-speed.md``).
"""
from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, ClassVar

import numpy as np

from estimator.base import (
    AZIMUTH,
    NOISE,
    OPTICS,
    PRIORS,
    Estimate,
    Estimator,
    Flag,
    check_window_size,
    register,
    validate_azimuth,
    validate_inputs,
    window_centre,
)
from estimator.bound import covariance_from_fisher
from estimator.forward import FullForward, GridForward, ShiftForward
from estimator.lm import ABANDONED, MAX_ITER, LMSettings, levenberg_marquardt
from simulator import validate
from simulator.optics.forward import ForwardModel

_DATASET = ForwardModel()  # the synthetic data set's optics and noise: the defaults below

__all__ = ["MaximumLikelihood", "MLEFit", "border_background", "without_signal", "FORWARD_MODELS"]

#: The fit-time forward models (``MaximumLikelihood.forward``): the spot model itself, or the pupil field
#: of each spot's prior kept and only the shift re-evaluated (:class:`estimator.forward.ShiftForward`).
FORWARD_MODELS = ("full", "shift", "grid")
#: Starting points (``MaximumLikelihood.start``): ``"model"`` takes the likelier of the model-corrected
#: centroid (``"cog"``) and the template's cross-correlation peak (``"correlation"``); ``"atcog"`` and
#: ``"windowed"`` start from that classic estimator's position (the window centre where it flags);
#: ``"net"`` from the shipped robust network's position at the spot's prior (``estimator.net``: trained on
#: the data set's optics and 32 x 32 windows, which it needs).
START_POINTS = ("model", "cog", "correlation", "atcog", "windowed", "net")


@functools.lru_cache(maxsize=1)
def _shipped_net() -> Any:
    """The shipped ``net`` estimator of the ``"net"`` start, built once per process (torch loads then)."""
    from estimator import get

    return get("net")


def without_signal(data: np.ndarray) -> np.ndarray:
    """``(B,)`` bool: windows with nothing to fit, every pixel <= 0 or every pixel equal (no light above the
    background anywhere); the fit returns ``Flag.NO_SIGNAL`` for them without iterating."""
    top = data.max(axis=(1, 2))
    return (top <= 0) | (top == data.min(axis=(1, 2)))


def border_background(windows: np.ndarray) -> np.ndarray:
    """Median of the one-pixel border of each ``(B, H, W)`` window, ``(B,)`` (robust to a spot on one side)."""
    border = np.concatenate(
        [windows[:, 0, :], windows[:, -1, :], windows[:, 1:-1, 0], windows[:, 1:-1, -1]], axis=1
    )
    return np.median(border, axis=1)


def _cog(weights: np.ndarray) -> np.ndarray:
    h, w = weights.shape[1:]
    total = weights.sum(axis=(1, 2))
    safe = np.where(total > 0, total, 1.0)
    x = (weights.sum(axis=1) * np.arange(w)).sum(axis=1) / safe
    y = (weights.sum(axis=2) * np.arange(h)).sum(axis=1) / safe
    centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    return np.where(total[:, None] > 0, np.stack([x, y], axis=1), centre)


def _correlation_peak(data: np.ndarray, template: np.ndarray) -> np.ndarray:
    """Integer shift ``(dx, dy)``, each within half the window, maximising the linear cross-correlation of
    ``data`` with ``template`` (both ``(B, H, W)``).

    The transforms are ``H + H // 2`` by ``W + W // 2`` (rounded up to a fast length): enough that no shift
    within half the window wraps around (a larger shift would put the template's centre outside the
    window); float32, as only the argmax is used.
    """
    from scipy import fft

    b, h, w = data.shape
    size = (fft.next_fast_len(h + h // 2, real=True), fft.next_fast_len(w + w // 2, real=True))
    workers = -1 if b >= 64 else 1           # threads pay off only for a batch
    fd = fft.rfft2(data.astype(np.float32), s=size, workers=workers)
    ft = fft.rfft2(template.astype(np.float32), s=size, workers=workers)
    corr = fft.irfft2(fd * np.conj(ft), s=size, workers=workers)
    sy, sx = np.fft.fftfreq(size[0], 1.0 / size[0]), np.fft.fftfreq(size[1], 1.0 / size[1])   # signed shifts
    corr[:, np.abs(sy) > h // 2, :] = -np.inf
    corr[:, :, np.abs(sx) > w // 2] = -np.inf
    dy, dx = np.unravel_index(np.argmax(corr.reshape(b, -1), axis=1), size)
    return np.stack([sx[dx], sy[dy]], axis=1).astype(np.float64)


@dataclasses.dataclass(frozen=True)
class MLEFit:
    """Full result of :meth:`MaximumLikelihood.fit` for ``B`` spots (window coordinates).

    Attributes
    ----------
    theta : numpy.ndarray
        ``(B, 4)`` float64 ``(x, y, flux, background)``: window px, e- over the whole plane, e- per pixel.
    covariance : numpy.ndarray
        ``(B, 4, 4)`` inverse Fisher matrix at ``theta`` (the bound there; ``inf`` diagonal if singular).
    start : numpy.ndarray
        ``(B, 4)`` the starting point.
    log_likelihood : numpy.ndarray
        ``(B,)`` shifted-Poisson log-likelihood at ``theta`` (without the data-only constant).
    iterations : numpy.ndarray
        ``(B,)`` int, iterations used.
    flags : numpy.ndarray
        ``(B,)`` uint8 :class:`estimator.Flag` bits.
    """

    theta: np.ndarray
    covariance: np.ndarray
    start: np.ndarray
    log_likelihood: np.ndarray
    iterations: np.ndarray
    flags: np.ndarray

    @property
    def converged(self) -> np.ndarray:
        """``(B,)`` bool, no flag set."""
        return self.flags == 0


@register("mle")
@dataclasses.dataclass(frozen=True)
class MaximumLikelihood(Estimator):
    """Maximum-likelihood fit of ``(x, y, flux, background)`` through the spot model (module notes).

    Rule: maximise the shifted-Poisson log-likelihood of the window under the forward model at the prior
    Seidel vector (zero where ``priors`` is ``None``) in the aberration frame at ``azimuth_rad`` (the
    interface's keyword, passed on to the spot model; ``None`` is azimuth 0: ``t = 0`` along the window's
    +x axis, as in the data set). Priors of a field-dependent calibration must come with their azimuth,
    or the model renders coma and astigmatism along the wrong direction. The optics and the noise must be those that made
    the windows: :meth:`from_forward` with their :class:`simulator.optics.ForwardModel` (for the synthetic
    data set its manifest ``config``, :meth:`from_dataset_config`).

    It declares :attr:`needs` priors, azimuth, optics and noise: :meth:`from_forward` sets the optics,
    the numerics and ``read_noise_e`` (the effective Gaussian noise) from the forward model.

    Parameters
    ----------
    pixels_per_lambda_f_over_d, w0_over_r, window, stop
        :class:`simulator.optics.SpotModel` optics (defaults: the data set's, ``ForwardModel()``). Windows
        of another size are rejected.
    numerics : simulator.optics.Numerics or None
        Spot-model numerics (``None``: the default ``Numerics()``, the data set's).
    read_noise_e : float
        Read noise sigma_r in e- rms, >= 0 (default: the data set's, ``ForwardModel().read_noise_e``).
    gain_e_per_adu : float
        Conversion gain, > 0 (data set windows are e-: 1).
    max_iter : int
        Iteration limit, >= 1.
    xtol_px : float
        Convergence: an accepted position step below this, px.
    ltol : float
        Convergence: the Levenberg-Marquardt step predicts a log-likelihood gain ``grad . step`` below this
        (a gain ``g`` is a remaining position change of about ``sqrt(2 g)`` of the bound: 1e-4 is 1.4e-2 of
        it, which adds 1e-4 to the RMSE in quadrature; 1e-6 costs about one more iteration a spot).
    max_step_px : float
        Largest position step per iteration, px (the likelihood of an aberrated spot has side maxima a
        speckle apart; small steps keep the fit on the start's peak).
    damping : float
        Initial Levenberg-Marquardt damping ``lambda`` (> 0; divided by 3.3 on every accepted step, floored
        at 1e-7, and multiplied by 10 on a rejected one).
    margin_px : float
        How far beyond the window's pixel area a position may go before the fit is abandoned, px.
    min_flux_sigma : float
        ``Flag.NO_SIGNAL`` where ``flux < min_flux_sigma * sigma_flux`` (the fitted flux's own bound): the
        window holds no detectable spot. A fit to pure noise finds its brightest blob at 2 to 4 sigma
        (200 all-background windows: median 2.6, maximum 3.98); the data set's faintest spots sit at 4.8
        or more at their truth, so 4 flags every noise window seen and a few of the faintest spots.
    alias_tolerance : float
        Fraction of pupil energy allowed to alias (``Numerics.alias_tolerance``) during the fit, at least
        the numerics' own. The data set's draws pass 1e-7 at their truth, but a prior at the corner of the
        range (``|S_i| = 4 pi`` on every term) reaches 1.2e-7 and a trial position elsewhere in the window
        may exceed it; 1e-4 of aliased energy changes no pixel by more than 1e-4 of the spot's energy.
        Beyond it :meth:`estimate` raises a ``ValueError`` naming ``priors``.
    min_energy_fraction : float
        ``Flag.TRUNCATED`` where the fitted spot keeps less than this fraction of its light inside the
        window (the model's window sum at the fit; it is 1 over the whole image plane). Below one half the
        fit rests on the spot's wings, where the prior's aberrations shape the light most and a wrong
        local maximum of the likelihood is likeliest; its sigma is then not to be trusted. 0 disables it.
    max_misfit_sigma : float
        ``Flag.MISFIT`` where the fit's goodness of fit (:meth:`misfit_sigma`, the deviance in standard
        deviations of its noise distribution) exceeds this. Noise alone stays below 5; a fit stuck on a
        wrong local maximum (a strongly aberrated spot mostly outside the window matched by one inside,
        seen at 8 to 600), a saturated spot or a model that is not the data's lies above. ``inf`` disables it.
    forward : {"grid", "shift", "full"}
        The fit-time forward model. ``"grid"`` (default): each spot's intensity sampled once on a fine grid
        and interpolated (:class:`estimator.forward.GridForward`; the spot model's pixels to about 1e-6 of
        the peak). ``"shift"``: each spot's pupil field at its prior computed once per fit and only the
        shift re-evaluated, as two batched matrix products with one kernel shared by all spots
        (:class:`estimator.forward.ShiftForward`; the same pixels to ~1e-6 of the peak). ``"full"``: the
        spot model at every evaluation. ``"grid"`` and ``"shift"`` skip the model's per-call aliasing
        check at trial positions (the priors are still checked at the window centre).
    start : str
        The starting point, one of :data:`START_POINTS` (module notes); default ``"model"``.
    batch_size : int
        Spots fitted together (1 to 2**20): it bounds the memory of a call (about 100 kB a spot with the
        grid model); the results depend on it only through the rounding of the float32 model's
        products, which BLAS may block differently for another number of spots (AVX2 CPUs: ~1e-7 px).
    """

    needs: ClassVar[frozenset[str]] = frozenset({PRIORS, AZIMUTH, OPTICS, NOISE})

    pixels_per_lambda_f_over_d: float = _DATASET.pixels_per_lambda_f_over_d
    w0_over_r: float = _DATASET.w0_over_r
    window: int = _DATASET.window
    stop: bool = _DATASET.stop
    numerics: Any = None
    read_noise_e: float = _DATASET.read_noise_e
    gain_e_per_adu: float = 1.0
    max_iter: int = 40
    xtol_px: float = 1e-5
    ltol: float = 1e-4
    max_step_px: float = 1.0
    damping: float = 1e-3
    margin_px: float = 2.0
    min_flux_sigma: float = 4.0
    alias_tolerance: float = 1e-4
    min_energy_fraction: float = 0.5
    max_misfit_sigma: float = 8.0
    forward: str = "grid"
    start: str = "model"
    batch_size: int = 256

    def __post_init__(self) -> None:
        validate.choice("forward", self.forward, FORWARD_MODELS)
        validate.choice("start", self.start, START_POINTS)
        if self.start == "net" and self.window != 32:
            raise validate.fail("start", f"another start point than 'net' for a {self.window} px window (the network "
                                "takes 32 x 32 windows)", self.start)
        for name, low_open in (("read_noise_e", False), ("gain_e_per_adu", True), ("xtol_px", True), ("ltol", True),
                               ("max_step_px", True), ("damping", True), ("margin_px", False), ("min_flux_sigma", False),
                               ("alias_tolerance", True), ("min_energy_fraction", False)):
            validate.number(name, getattr(self, name), 0.0, low_open=low_open)
        if self.max_misfit_sigma != math.inf:  # inf: no misfit check
            validate.number("max_misfit_sigma", self.max_misfit_sigma, 0.0, low_open=True)
        validate.integer("max_iter", self.max_iter, 1, 10_000)
        validate.integer("batch_size", self.batch_size, 1, 1 << 20)
        from simulator.optics import Numerics, SpotModel

        numerics = self.numerics if self.numerics is not None else Numerics()
        # Only the sampling check is relaxed: the pixel values are those of the given numerics.
        numerics = dataclasses.replace(numerics, alias_tolerance=max(numerics.alias_tolerance, self.alias_tolerance))
        model = SpotModel(self.pixels_per_lambda_f_over_d, self.w0_over_r, window=self.window, stop=self.stop,
                          numerics=numerics)
        object.__setattr__(self, "_model", model)

    @classmethod
    def from_dataset_config(cls, config: dict, **options: Any) -> "MaximumLikelihood":
        """The estimator matching a data set's manifest ``config`` (optics, numerics, read noise), gain 1:
        :meth:`from_forward` of ``ForwardModel.from_dict(config)``.

        With an ADC (``adc``) the read noise is the effective ``sqrt(sigma_r^2 + g^2 / 12)``. A set that
        draws a read noise per spot (``read_noise_e_range``) raises ``NotImplementedError``: the fit
        models one read noise for every window of a batch."""
        return cls.from_forward(ForwardModel.from_dict(config), **options)

    @classmethod
    def from_optics(cls, optics: Any, **options: Any) -> "MaximumLikelihood":
        """The estimator for a bench's optics (:class:`estimator.spacing.roster.Optics`, a
        :class:`simulator.optics.ForwardModel`): :meth:`from_forward` (``options`` replace any keyword)."""
        return cls.from_forward(optics, **options)

    @property
    def model(self) -> Any:
        """The :class:`simulator.optics.SpotModel` the fit uses."""
        return self._model

    # ------------------------------------------------------------------------------------------
    def _estimate_local(self, windows: np.ndarray, priors: np.ndarray | None) -> Estimate:
        return self._estimate_local_at_azimuth(windows, priors, np.zeros(windows.shape[0]))

    def _estimate_local_at_azimuth(self, windows: np.ndarray, priors: np.ndarray | None,
                                   azimuth_rad: np.ndarray) -> Estimate:
        fit = self.fit(windows, priors, azimuth_rad=azimuth_rad)
        sigma = np.sqrt(np.stack([fit.covariance[:, 0, 0], fit.covariance[:, 1, 1]], axis=1))
        return Estimate(fit.theta[:, :2], sigma, fit.flags)

    def fit(self, windows: Any, priors: Any = None, azimuth_rad: Any = None) -> MLEFit:
        """Fit ``(B, H, W)`` windows (ADU, any real dtype) with priors ``(B, 5)`` rad or ``None`` in the
        aberration frame at ``azimuth_rad`` (scalar or ``(B,)`` rad, ``None`` is 0).

        Inputs are checked as by :meth:`estimate`; the parameters are in window pixels (no origins).
        """
        windows, priors, _ = validate_inputs(windows, priors)
        phi = validate_azimuth(azimuth_rad, windows.shape[0])
        b, h, w = windows.shape
        check_window_size(windows.shape, self.window)
        seidel = np.zeros((b, 5)) if priors is None else np.asarray(priors, dtype=np.float64)
        self._check_priors(seidel, w, h, phi)
        step = self.batch_size
        parts = [self._fit_batch(windows[lo:lo + step], seidel[lo:lo + step], phi[lo:lo + step])
                 for lo in range(0, b, step)] or [self._fit_batch(windows, seidel, phi)]
        if len(parts) == 1:
            return parts[0]
        return MLEFit(*(np.concatenate([getattr(f, k.name) for f in parts]) for k in dataclasses.fields(MLEFit)))

    def _fit_batch(self, windows: np.ndarray, seidel: np.ndarray, phi: np.ndarray) -> MLEFit:
        """:meth:`fit` of checked inputs, all at once (``batch_size`` spots at most)."""
        b, h, w = windows.shape
        data = windows * self.gain_e_per_adu
        empty = without_signal(data)
        if empty.any():
            return self._fit_around_empty(windows, seidel, phi, empty)
        s2 = self.read_noise_e ** 2
        counts = np.maximum(data + s2, 0.0)
        forward = self._forward(seidel, phi)
        theta0, intensity, loglik = self._start(data, counts, forward, seidel, phi)
        flags = np.zeros(b, dtype=np.uint8)
        problem = _LikelihoodProblem(self, forward, counts, intensity, s2)
        lo = np.array([-0.5 - self.margin_px, -0.5 - self.margin_px])
        hi = np.array([w - 0.5 + self.margin_px, h - 0.5 + self.margin_px])

        def valid(idx: np.ndarray, trial: np.ndarray) -> np.ndarray:
            return np.all(np.isfinite(trial), axis=1) & np.all((trial[:, :2] >= lo) & (trial[:, :2] <= hi), axis=1)

        settings = LMSettings(max_iter=self.max_iter, step_tol=self.xtol_px, step_tol_on_accept=True,
                              gain_tol=self.ltol, lam0=self.damping, lam_min=1e-7, lam_max=1e10)
        result = levenberg_marquardt(problem, theta0, -loglik, settings, valid=valid)
        theta, loglik, iterations = result.theta, -result.cost, result.iterations
        intensity, grad_xy, need_jac = problem.intensity, problem.grad_xy, problem.need_jac
        flags[result.status == ABANDONED] |= np.uint8(Flag.FALLBACK)
        flags[result.status == MAX_ITER] |= np.uint8(Flag.NOT_CONVERGED)
        failed = (flags & np.uint8(Flag.FALLBACK)) != 0
        theta[failed] = theta0[failed]
        # The bound at the solution: one more Jacobian where the last accepted point has none.
        stale = np.flatnonzero(need_jac & ~failed)
        if stale.size:
            grad_xy[stale] = forward.jacobian(stale, theta[stale, :2])
        if failed.any():
            f = np.flatnonzero(failed)
            intensity[f] = forward.value(f, theta[f, :2])
            grad_xy[f] = forward.jacobian(f, theta[f, :2])
            loglik[f] = self._loglik(theta[f], intensity[f], counts[f], s2)
        v = self._variance(theta, intensity, s2)
        cov = covariance_from_fisher(_fisher(self._derivatives(theta, intensity, grad_xy), v))
        sigma_flux = np.sqrt(cov[:, 2, 2])
        weak = ~(theta[:, 2] >= self.min_flux_sigma * sigma_flux)
        flags[weak] |= np.uint8(Flag.NO_SIGNAL)
        # The fitted spot's energy fraction inside the window (the model sums to 1 over the whole plane).
        flags[~(intensity.sum(axis=(1, 2)) >= self.min_energy_fraction)] |= np.uint8(Flag.TRUNCATED)
        flags[~(self.misfit_sigma(counts, v) <= self.max_misfit_sigma)] |= np.uint8(Flag.MISFIT)
        return MLEFit(theta, cov, theta0, loglik, iterations, flags)

    @staticmethod
    def misfit_sigma(counts: np.ndarray, variance: np.ndarray) -> np.ndarray:
        """Goodness of fit in standard deviations: ``(D - k) / sqrt(2 k)`` with the deviance
        ``D = 2 sum(c log(c / v) - (c - v))`` of the shifted-Poisson counts ``c`` against the fitted ``v``
        and ``k`` the window's pixels minus the 4 parameters; ``(B,)``. A fit that describes the window
        gives values near 0 to 1 (3000 noisy spots at 2 e- background, 3 e- read noise, 1e1 to 1e7 e-:
        99.9 % below 4.5, largest 4.8)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            term = np.where(counts > 0, counts * np.log(counts / variance), 0.0) - (counts - variance)
        k = counts.shape[1] * counts.shape[2] - 4
        return (2.0 * term.sum(axis=(1, 2)) - k) / math.sqrt(2.0 * k)

    def _fit_around_empty(self, windows: np.ndarray, seidel: np.ndarray, azimuth_rad: np.ndarray,
                          empty: np.ndarray) -> MLEFit:
        """Fit the windows that hold signal; the others (:func:`without_signal`) get ``Flag.NO_SIGNAL``, the
        window centre, zero flux, their border background and an infinite covariance, without a fit."""
        b, h, w = windows.shape
        theta = np.zeros((b, 4))
        theta[:, :2] = window_centre(windows.shape)
        theta[:, 3] = border_background(windows * self.gain_e_per_adu)
        cov = np.zeros((b, 4, 4))
        cov[:, np.arange(4), np.arange(4)] = np.inf
        start, loglik = theta.copy(), np.full(b, np.nan)
        iterations, flags = np.zeros(b, dtype=np.int64), np.full(b, np.uint8(Flag.NO_SIGNAL))
        keep = ~empty
        if keep.any():
            inner = self._fit_batch(windows[keep], seidel[keep], azimuth_rad[keep])
            theta[keep], cov[keep], start[keep] = inner.theta, inner.covariance, inner.start
            loglik[keep], iterations[keep], flags[keep] = inner.log_likelihood, inner.iterations, inner.flags
        return MLEFit(theta, cov, start, loglik, iterations, flags)

    def _check_priors(self, seidel: np.ndarray, w: int, h: int, azimuth_rad: np.ndarray) -> None:
        from simulator.optics import SamplingError

        centre = np.broadcast_to(np.array([(w - 1) / 2.0, (h - 1) / 2.0]), (seidel.shape[0], 2))
        try:
            self._model.check_sampling(seidel, centre, azimuth_rad)
        except SamplingError as err:
            raise ValueError(f"priors: the spot model cannot represent these Seidel vectors: {err}") from err

    # ------------------------------------------------------------------------------------------
    def _forward(self, seidel: np.ndarray, azimuth_rad: np.ndarray) -> Any:
        """The fit-time forward model of ``B`` spots at their fixed priors (``forward``)."""
        if self.forward == "shift":
            return ShiftForward(self._model, seidel, azimuth_rad)
        if self.forward == "grid":
            return GridForward(self._model, seidel, azimuth_rad)
        return FullForward(self._model, seidel, azimuth_rad)

    def _start(self, data: np.ndarray, counts: np.ndarray, forward: Any, seidel: np.ndarray, phi: np.ndarray):
        """The starting point of every spot (``start``, module notes) with its model intensity and
        log-likelihood: of several candidates, the one with the highest likelihood."""
        b, h, w = data.shape
        everyone = np.arange(b)
        centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
        template = forward.value(everyone, np.broadcast_to(centre, (b, 2)))
        energy = template.sum(axis=(1, 2))
        bkg = border_background(data)
        excess = data - bkg[:, None, None]
        candidates = []
        if self.start in ("model", "cog"):
            candidates.append(_cog(np.maximum(excess, 0.0)) - (_cog(template) - centre))
        if self.start in ("model", "correlation"):
            candidates.append(centre + _correlation_peak(excess, template))
        if self.start in ("atcog", "windowed"):
            from estimator import get

            est = get(self.start).estimate(data)
            candidates.append(np.where((est.flags == 0)[:, None], est.xy, centre))
        if self.start == "net":
            candidates.append(_shipped_net().estimate(data, seidel, azimuth_rad=phi).xy)
        k = len(candidates)
        positions = np.clip(np.concatenate(candidates), [0.0, 0.0], [w - 1.0, h - 1.0])
        # Floor: one standard deviation of the window sum, so a faint or absent spot starts positive.
        flux = np.maximum(excess.sum(axis=(1, 2)), np.sqrt(bkg.clip(0.0) + self.read_noise_e ** 2 + 1.0) * h)
        flux = flux / np.maximum(energy, 1e-3)
        bkg = np.maximum(bkg, self._background_floor(self.read_noise_e ** 2))
        theta = np.concatenate([positions, np.tile(np.stack([flux, bkg], axis=1), (k, 1))], axis=1)
        intensity = forward.value(np.tile(everyone, k), positions)
        loglik = self._loglik(theta, intensity, np.tile(counts, (k, 1, 1)), self.read_noise_e ** 2)
        pick = everyone + b * np.argmax(loglik.reshape(k, b), axis=0)   # the first of equals, as before
        return theta[pick], intensity[pick], loglik[pick]

    @staticmethod
    def _derivatives(theta: np.ndarray, intensity: np.ndarray, grad_xy: np.ndarray) -> np.ndarray:
        """``(B, 4, H * W)`` d mu / d (x, y, flux, background)."""
        b = intensity.shape[0]
        out = np.empty((b, 4, intensity[0].size))
        np.multiply(theta[:, 2, None, None], grad_xy.reshape(b, 2, -1), out=out[:, :2])
        out[:, 2] = intensity.reshape(b, -1)
        out[:, 3] = 1.0
        return out

    @staticmethod
    def _variance(theta: np.ndarray, intensity: np.ndarray, s2: float) -> np.ndarray:
        v = theta[:, 2, None, None] * intensity
        v += (theta[:, 3] + s2)[:, None, None]
        return np.maximum(v, 1e-12, out=v)

    def _loglik(self, theta: np.ndarray, intensity: np.ndarray, counts: np.ndarray, s2: float) -> np.ndarray:
        v = self._variance(theta, intensity, s2)
        return np.einsum("bij,bij->b", counts, np.log(v)) - v.sum(axis=(1, 2))

    def _bounded(self, theta: np.ndarray, step: np.ndarray, s2: float) -> np.ndarray:
        pos = np.abs(step[:, :2]).max(axis=1)
        factor = np.where(pos > self.max_step_px, self.max_step_px / np.maximum(pos, 1e-300), 1.0)
        new = theta + step * factor[:, None]
        new[:, 2] = np.maximum(new[:, 2], 0.1 * theta[:, 2])
        # At most half-way to the floor per step: every v_k = mu_k + sigma_r^2 stays positive.
        new[:, 3] = np.maximum(new[:, 3], 0.5 * (theta[:, 3] + self._background_floor(s2)))
        return new

    @staticmethod
    def _background_floor(s2: float) -> float:
        """Lowest background allowed: ``-sigma_r^2 / 2`` (0 without read noise), e- per pixel."""
        return -0.5 * s2


class _LikelihoodProblem:
    """The fit's problems for :func:`estimator.lm.levenberg_marquardt`: cost ``-L``, Fisher-scoring normal
    equations, the ``(x, y)`` Jacobian evaluated once per accepted point (``need_jac``)."""

    def __init__(self, fit: MaximumLikelihood, forward: Any, counts: np.ndarray, intensity: np.ndarray,
                 s2: float) -> None:
        b, h, w = counts.shape
        self.fit, self.forward, self.counts, self.s2 = fit, forward, counts, s2
        self.intensity = intensity
        self.grad_xy = np.zeros((b, 2, h, w))
        self.need_jac = np.ones(b, dtype=bool)
        self.combined = hasattr(forward, "stacked")

    def normal(self, a: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        stale = self.need_jac[a]
        jac_idx = a[stale]
        if jac_idx.size:
            self.grad_xy[jac_idx] = self.forward.jacobian(jac_idx, theta[stale, :2])
            self.need_jac[jac_idx] = False
        fit = self.fit
        deriv = fit._derivatives(theta, self.intensity[a], self.grad_xy[a])
        v = fit._variance(theta, self.intensity[a], self.s2)
        resid = (self.counts[a] / v - 1.0).reshape(a.size, -1, 1)
        return _fisher(deriv, v), (deriv @ resid)[:, :, 0]

    def propose(self, a: np.ndarray, theta: np.ndarray, step: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        trial = self.fit._bounded(theta, step, self.s2)
        return trial, np.abs(trial[:, :2] - theta[:, :2]).max(axis=1)

    def cost(self, a: np.ndarray, trial: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.combined:   # the Jacobian comes almost free with the value: kept with it as the state
            state = self.forward.stacked(a, trial[:, :2])
            i_trial = state[:, 0]
        else:
            i_trial = state = self.forward.value(a, trial[:, :2])
        return -self.fit._loglik(trial, i_trial, self.counts[a], self.s2), state

    def accept(self, acc: np.ndarray, state: np.ndarray) -> None:
        if self.combined:
            self.intensity[acc], self.grad_xy[acc] = state[:, 0], state[:, 1:]
            self.need_jac[acc] = False
        else:
            self.intensity[acc] = state
            self.need_jac[acc] = True


def _fisher(deriv: np.ndarray, variance: np.ndarray) -> np.ndarray:
    """``(B, 4, 4)`` Fisher matrices ``sum_k d_i d_j / v_k`` of derivatives ``(B, 4, K)`` and variances ``(B, ...)``."""
    return (deriv / variance.reshape(deriv.shape[0], 1, -1)) @ deriv.transpose(0, 2, 1)
