"""Model-corrected centroids (``atcog-mc``, ``windowed-mc``, ``gfit-mc``): a classic estimator minus the
bias that the forward spot model predicts at the prior.

A centroid of an aberrated spot is biased: coma and tilt move the light away from the paraxial point, and
the estimator's own rule (threshold, Gaussian window, Gaussian model) weighs the light its own way. With
the forward model :class:`simulator.optics.SpotModel` and the prior Seidel vector the bias can be computed
directly. Fixed-point rule, per spot (window pixels)::

    x_0 = base(window)
    for k in 0 .. passes - 1:
        m_k = S * I(prior, x_k) + B            # noiseless expected window, the spot's paraxial point at x_k
        offset_k = base(m_k) - x_k             # the bias the base estimator shows there
        x_{k+1} = x_0 - offset_k

``I`` is the model's pixel-integrated intensity (unit total over the plane) in the aberration frame at
``azimuth_rad``, rendered through :class:`estimator.forward.GridForward` (each distinct prior's intensity
sampled once per 8 px cell of positions and interpolated; the spot model's pixels to about 1e-6 of the
peak, after the spot model's own aliasing check at every position); ``B`` is the median of the window's
border (the base estimator's own border, 2 px) and ``S = (sum(window) - B H W) / sum(I(prior, x_0))``, the
background-subtracted window sum over the model's energy in the window (at least one standard deviation of
that sum, so a faint spot renders positive). The error after ``k`` passes is of order ``|b'|^k |b|`` for a
bias ``b`` of slope ``b'`` across the window; ``b'`` is small where the spot lies inside the window (a
translated spot keeps its bias), so two passes reach the fixed point to well below the bound
(``docs/benchmarks/model-corrected.md``).

Signal and background. The three base estimators are invariant to an affine change ``S I + B`` of a
noiseless window: ``atcog`` thresholds at the border median plus ``k`` border MADs (both scale with
``S`` and shift with ``B``), ``windowed`` subtracts the border median and its window width is a
half-light radius, and ``gfit``'s least-squares fit absorbs ``S`` and ``B`` into its amplitude and
background (its damping is scale-free). The bias of the noiseless window therefore does not depend on the
``S`` and ``B`` used to render it; they are estimated from the window all the same (the estimate renders
the window the data would have, and ``S`` enters ``sigma_xy``).

Flags. A window flagged by the base estimator keeps its flags and its base position (no correction; the
bits in ``correct_flags``, e.g. ``NOT_CONVERGED``, are corrected all the same and keep their flags). A
correction is abandoned, with :attr:`~estimator.base.Flag.FALLBACK` and the base position, where an
offset is not finite or larger than ``max_correction_px`` (default: the window size), where an iterate
leaves the window's pixel area, or where the base estimator flags the model window even after
:data:`RETRIES` re-renders, each halfway towards the window centre (a spot near the edge, rendered at its
biased estimate, moves by the bias once more and may leave the window; the bias of a translated spot is
nearly the same, and the next pass refines the position).

Uncertainty. ``sigma_xy`` is the base estimator's, propagated through the correction: ``gfit``'s own
(least-squares covariance scaled by the residual variance); for ``atcog`` and ``windowed`` the first-order
(delta-method) propagation of the pixel noise through the estimator's rule, with per-pixel variance
``sigma_b^2 + max(d - B, 0) / g`` (``sigma_b`` the border's 1.4826 MAD, ``g`` = ``gain_e_per_adu``); then
divided per axis by ``|1 + b'|``, the slope of the fixed point ``x* = x_0 - b(x*)``, from the secant of the
last two passes' offsets (1 with fewer than two passes or an iterate step below 1e-3 px; clipped to
``[0.5, 2]``).

Tabulation and cache. A prior that repeats (a bench sequence: one Seidel vector per spot) need not pay for
the model per frame: the offset and the model's energy in the window are tabulated per distinct prior
(rounded to ``prior_quantum_rad``), azimuth and unit pixel cell, on a grid of ``table_phases`` steps per
pixel and axis (plus one node of margin on each side), and read by Catmull-Rom (bicubic) interpolation.
The noiseless bias does not depend on the signal and background (above), so the table has no signal
axis. The tables live in a module-level least-recently-used cache (:func:`clear_cache`,
:data:`CACHE_TABLES` entries) keyed by the prior, the optics and numerics of the model, the base estimator
and its options, so every estimator instance with the same optics shares them. ``tabulate="auto"``
tabulates the priors that occur at least ``table_min_spots`` times in one call or that have a table
already; ``"on"`` every prior; ``"off"`` none (every spot renders its own model windows). A tabulated
offset differs from the rendered one by the interpolation error (measured in
``docs/benchmarks/model-corrected.md``), so with ``"auto"`` a spot's answer can depend on which other
spots share its call at that level.
"""
from __future__ import annotations

import collections
import dataclasses
import math
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from estimator.base import (
    AZIMUTH,
    OPTICS,
    PRIORS,
    Estimate,
    Estimator,
    Flag,
    check_window_size,
    register,
    validate_azimuth,
    validate_inputs,
)
from estimator.classic import AdaptiveThresholdCoG, border_statistics
from estimator.gfit import GaussianFit, gaussian_profile
from estimator.windowed import WindowedCentroid
from simulator import validate
from simulator.optics.forward import ForwardModel

_DATASET = ForwardModel()  # the synthetic data set's optics: the defaults below

__all__ = [
    "CACHE_TABLES",
    "Correction",
    "CorrectedATCoG",
    "CorrectedGaussianFit",
    "CorrectedWindowed",
    "ModelCorrected",
    "cache_info",
    "clear_cache",
]

BASES: dict[str, type[Estimator]] = {"atcog": AdaptiveThresholdCoG, "windowed": WindowedCentroid, "gfit": GaussianFit}
"""Base estimator name -> class."""

CACHE_TABLES = 4096
"""Tables kept by the module-level cache (each ``(table_phases + 3)^2 x 3`` float64: 2.9 kB at 8 phases)."""

TABULATE_MODES = ("auto", "on", "off")
UPDATE_RULES = ("fixed-point", "broyden")
RETRIES = 2
"""Re-renders, each halfway to the window centre, of a model window the base estimator flags."""

_TABLES: collections.OrderedDict[tuple, np.ndarray] = collections.OrderedDict()
_PRIORS: collections.Counter[tuple] = collections.Counter()  # (scope, prior key) -> tables held
_STATS = {"hits": 0, "misses": 0, "renders": 0}


def clear_cache() -> None:
    """Empty the module-level table cache and reset its counters."""
    _TABLES.clear()
    _PRIORS.clear()
    for key in _STATS:
        _STATS[key] = 0


def cache_info() -> dict[str, int]:
    """``{"tables", "hits", "misses", "renders"}``: tables held, table look-ups found and built, and model
    windows rendered for tables since the last :func:`clear_cache`."""
    return {"tables": len(_TABLES), **_STATS}


@dataclasses.dataclass(frozen=True)
class Correction:
    """Full result of :meth:`ModelCorrected.correct` for ``B`` spots (window pixels, no origins).

    Attributes
    ----------
    xy : numpy.ndarray
        ``(B, 2)`` float64 corrected positions (the base position where no correction was applied).
    sigma_xy : numpy.ndarray
        ``(B, 2)`` float64 one-sigma uncertainty, px (module notes; ``inf`` where the base has none).
    flags : numpy.ndarray
        ``(B,)`` uint8 :class:`~estimator.base.Flag` bits.
    base_xy : numpy.ndarray
        ``(B, 2)`` the base estimator's positions ``x_0``.
    xy_by_pass : numpy.ndarray
        ``(passes + 1, B, 2)`` the iterates ``x_0 .. x_passes`` (rows after a spot's correction was
        abandoned, or for a spot never corrected, repeat its base position).
    offset : numpy.ndarray
        ``(B, 2)`` the last offset subtracted (zero where none was).
    signal_e : numpy.ndarray
        ``(B,)`` the spot signal ``S`` used (window units; known or estimated).
    background : numpy.ndarray
        ``(B,)`` the background ``B`` used per pixel.
    corrected : numpy.ndarray
        ``(B,)`` bool, the correction was applied.
    tabulated : numpy.ndarray
        ``(B,)`` bool, the offsets came from a table.
    """

    xy: np.ndarray
    sigma_xy: np.ndarray
    flags: np.ndarray
    base_xy: np.ndarray
    xy_by_pass: np.ndarray
    offset: np.ndarray
    signal_e: np.ndarray
    background: np.ndarray
    corrected: np.ndarray
    tabulated: np.ndarray


def _broyden(jac: np.ndarray, dx: np.ndarray, dg: np.ndarray, min_step_px: float = 1e-3) -> np.ndarray:
    """Broyden's rank-one update of ``(n, 2, 2)`` Jacobians from a step ``dx`` and the change ``dg`` of the
    function; spots whose step is below ``min_step_px`` keep theirs (the windowed centroid's own stopping
    rule leaves ~2e-4 px of jitter in ``dg``). The result is kept within ``[0.25, 4]`` in determinant."""
    norm2 = np.einsum("ni,ni->n", dx, dx)
    use = norm2 > min_step_px ** 2
    out = jac.copy()
    if use.any():
        resid = dg[use] - np.einsum("nij,nj->ni", jac[use], dx[use])
        trial = jac[use] + resid[:, :, None] * dx[use][:, None, :] / norm2[use, None, None]
        det = np.linalg.det(trial)
        sane = np.isfinite(trial).all(axis=(1, 2)) & (det >= 0.25) & (det <= 4.0)
        idx = np.flatnonzero(use)[sane]
        out[idx] = trial[sane]
    return out


def _newton_step(jac: np.ndarray, x: np.ndarray, resid: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """``x - J^-1 resid`` per spot (the quasi-Newton step), ``fallback`` where ``J`` is singular."""
    det = np.linalg.det(jac)
    ok = np.abs(det) > 1e-6
    out = fallback.copy()
    if ok.any():
        out[ok] = x[ok] - np.linalg.solve(jac[ok], resid[ok][:, :, None])[:, :, 0]
    return out


def _catmull_rom(t: np.ndarray) -> np.ndarray:
    """``(n, 4)`` Catmull-Rom weights of the nodes ``-1, 0, 1, 2`` at fractions ``t`` in ``[0, 1)``."""
    t2, t3 = t * t, t * t * t
    return 0.5 * np.stack([-t3 + 2 * t2 - t, 3 * t3 - 5 * t2 + 2, -3 * t3 + 4 * t2 + t, t3 - t2], axis=1)


@dataclasses.dataclass(frozen=True)
class ModelCorrected(Estimator):
    """A base estimator minus the bias the spot model predicts at the prior (module notes).

    Subclasses name their base estimator in :attr:`base`. ``priors`` are required; ``azimuth_rad`` is
    the azimuth of their aberration frame (as for ``mle``). The optics must be those of the windows:
    :meth:`from_forward` with their :class:`simulator.optics.ForwardModel` (for the synthetic data set
    :meth:`from_dataset_config`). It declares :attr:`needs` priors, azimuth and optics, not the noise:
    the noise level comes from each window's border.

    Parameters
    ----------
    passes : int
        Fixed-point passes, 0 to 10 (0: the base estimator alone; default 2).
    pixels_per_lambda_f_over_d, w0_over_r, window, stop
        :class:`simulator.optics.SpotModel` optics (defaults: the data set's, ``ForwardModel()``). Windows
        of another size are rejected.
    numerics : simulator.optics.Numerics or None
        Spot-model numerics (``None``: ``Numerics()``, the data set's) before ``pupil_samples`` and
        ``alias_tolerance`` apply.
    pupil_samples : int or None
        Pupil samples of the correction's model (default 64; ``None`` keeps the numerics' own). The bias
        is a smooth moment of the window: 64 samples change it by at most 4e-7 px for Seidel terms within
        +-pi and 1.7e-4 px within +-4 pi against the data set's 96 (300 spots each, 32 px window), at half
        the cost.
    alias_tolerance : float
        Fraction of pupil energy allowed to alias (``Numerics.alias_tolerance``), at least the numerics'
        own (default 1e-3: 64 samples alias 7e-5 at worst over Seidel draws within +-4 pi, 1e-4 at the
        corner ``|S_i| = 4 pi``). Priors beyond it raise a ``ValueError`` naming ``priors``.
    base_options : dict
        Options of the base estimator (e.g. ``{"k_sigma": 2.0}`` for ``atcog``).
    gain_e_per_adu : float
        Conversion gain used for the shot-noise variance of ``sigma_xy`` (data set windows are e-: 1).
    tabulate : {"auto", "on", "off"}
        Which priors read their offsets from tables (module notes; default ``"auto"``).
    table_phases : int
        Table nodes per pixel and axis, 2 to 64 (default 8).
    table_min_spots : int
        ``"auto"``: spots of one prior in a call from which it is tabulated, >= 1 (default 256: a table of
        a pixel cell costs ``(table_phases + 3)^2`` = 121 renders, and the iterates of a sequence's spots
        fall in one to four cells).
    prior_quantum_rad : float
        Rounding of the prior (and the azimuth) in the table key, rad, > 0 (default 1e-6: only equal priors
        share a table). A table is computed at the rounded prior.
    cache : bool
        Keep tables in the module-level cache across calls (default True); without it a table lives for
        one call.
    max_correction_px : float or None
        Largest offset applied per axis, px (``None``: the window size); a larger one is ``FALLBACK``.
    update : {"fixed-point", "broyden"}
        ``x_{k+1} = x_0 - offset_k`` (default), or from the second pass on the quasi-Newton step
        ``x_k - J^-1 (base(m_k) - x_0)`` with Broyden's estimate ``J`` of ``d base(model(x)) / dx`` (fewer
        passes where the bias changes across the window, e.g. a wide spot near the window's edge).
    correct_flags : int
        :class:`~estimator.base.Flag` bits of the base estimator whose windows are corrected all the same
        (they keep the flags), e.g. ``4`` (``NOT_CONVERGED``); never ``NO_SIGNAL`` or ``INVALID``. Default 0.
    """

    base: ClassVar[str] = ""
    needs: ClassVar[frozenset[str]] = frozenset({PRIORS, AZIMUTH, OPTICS})

    passes: int = 2
    pixels_per_lambda_f_over_d: float = _DATASET.pixels_per_lambda_f_over_d
    w0_over_r: float = _DATASET.w0_over_r
    window: int = _DATASET.window
    stop: bool = _DATASET.stop
    numerics: Any = None
    pupil_samples: int | None = 64
    alias_tolerance: float = 1e-3
    base_options: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    gain_e_per_adu: float = 1.0
    tabulate: str = "auto"
    table_phases: int = 8
    table_min_spots: int = 256
    prior_quantum_rad: float = 1e-6
    cache: bool = True
    max_correction_px: float | None = None
    update: str = "fixed-point"
    correct_flags: int = 0

    def __post_init__(self) -> None:
        validate.choice("base", self.base, sorted(BASES))
        for name, lo, hi in (("passes", 0, 10), ("table_phases", 2, 64), ("table_min_spots", 1, 1 << 40)):
            validate.integer(name, getattr(self, name), lo, hi)
        for name in ("gain_e_per_adu", "prior_quantum_rad", "alias_tolerance"):
            validate.number(name, getattr(self, name), 0.0, low_open=True)
        if self.max_correction_px is not None:
            validate.number("max_correction_px", self.max_correction_px, 0.0, low_open=True)
        if validate.integer("correct_flags", self.correct_flags, 0, 255) & int(Flag.NO_SIGNAL | Flag.INVALID):
            raise validate.fail("correct_flags", "Flag bits without NO_SIGNAL or INVALID (e.g. 4, NOT_CONVERGED)",
                                self.correct_flags)
        validate.choice("update", self.update, UPDATE_RULES)
        validate.choice("tabulate", self.tabulate, TABULATE_MODES)
        validate.integer("window", self.window, 4, 512)
        validate.instance("base_options", self.base_options, Mapping)
        try:
            base = BASES[self.base](**dict(self.base_options))
        except TypeError as err:
            fields = [f.name for f in dataclasses.fields(BASES[self.base])]
            raise ValueError(f"base_options: {err}; options of {self.base!r}: {fields}") from err
        object.__setattr__(self, "_base", base)
        object.__setattr__(self, "_model", None)

    # ------------------------------------------------------------------------------------------
    @classmethod
    def from_dataset_config(cls, config: dict, **options: Any) -> "ModelCorrected":
        """The estimator for a data set's manifest ``config`` (its optics and numerics; the correction's
        own ``pupil_samples`` unless given): :meth:`from_forward` of ``ForwardModel.from_dict(config)``."""
        return cls.from_forward(ForwardModel.from_dict(config), **options)

    @classmethod
    def from_optics(cls, optics: Any, **options: Any) -> "ModelCorrected":
        """The estimator for a bench's optics (:class:`estimator.spacing.roster.Optics`, a
        :class:`simulator.optics.ForwardModel`): :meth:`from_forward`, its spot-model sampling (the read
        noise is not needed: the noise level comes from each window's border)."""
        return cls.from_forward(optics, **options)

    @property
    def base_estimator(self) -> Estimator:
        """The base estimator instance."""
        return self._base

    @property
    def model(self) -> Any:
        """The :class:`simulator.optics.SpotModel` of the correction (built on first use)."""
        if self._model is None:
            from simulator.optics import Numerics, SamplingError, SpotModel

            numerics = self.numerics if self.numerics is not None else Numerics()
            changes: dict[str, Any] = {"alias_tolerance": max(numerics.alias_tolerance, self.alias_tolerance)}
            if self.pupil_samples is not None:
                changes["pupil_samples"] = int(self.pupil_samples)
            try:
                numerics = dataclasses.replace(numerics, **changes)
                model = SpotModel(self.pixels_per_lambda_f_over_d, self.w0_over_r, window=int(self.window),
                                  stop=self.stop, numerics=numerics)
            except SamplingError as err:
                raise ValueError(f"pupil_samples: {err}") from err
            object.__setattr__(self, "_model", model)
        return self._model

    def _scope(self) -> tuple:
        """What, besides the prior and the cell, a table depends on (the cache key's prefix)."""
        m = self.model
        return (self.base, tuple(sorted((k, repr(v)) for k, v in dict(self.base_options).items())),
                m.p, m.w0_over_r, m.window, m.stop, repr(m.numerics), int(self.table_phases),
                float(self.prior_quantum_rad))

    # ------------------------------------------------------------------------------------------
    def _estimate_local(self, windows: np.ndarray, priors: np.ndarray | None) -> Estimate:
        return self._estimate_local_at_azimuth(windows, priors, np.zeros(windows.shape[0]))

    def _estimate_local_at_azimuth(self, windows: np.ndarray, priors: np.ndarray | None,
                                   azimuth_rad: np.ndarray) -> Estimate:
        result = self.correct(windows, priors, azimuth_rad)
        return Estimate(result.xy, result.sigma_xy, result.flags)

    def correct(self, windows: Any, priors: Any, azimuth_rad: Any = None, *, signal_e: Any = None,
                background: Any = None) -> Correction:
        """Correct the base estimate of ``(B, H, W)`` windows with priors ``(B, 5)`` rad in the aberration
        frame at ``azimuth_rad`` (scalar or ``(B,)`` rad, ``None`` is 0); window pixels, no origins.

        ``signal_e`` and ``background`` (scalar or ``(B,)``, window units) replace the window's own
        estimates of ``S`` and ``B`` (module notes), e.g. to compare with the truth.

        Raises
        ------
        ValueError
            Naming ``priors`` when they are ``None`` or the model cannot represent them, ``windows`` for a
            size other than the model's, or the argument for bad shapes and values.
        """
        if priors is None:
            raise ValueError(f"priors: {self.name or type(self).__name__} needs the (B, 5) Seidel prior of "
                             "every window (radians); got None")
        w, p, _ = validate_inputs(windows, priors)
        phi = validate_azimuth(azimuth_rad, w.shape[0])
        n, h, wd = w.shape
        check_window_size(w.shape, self.window)
        if isinstance(self._base, (GaussianFit, WindowedCentroid)):
            base, params = self._base.fit(w)        # gfit: its parameters; windowed: its window sigma
        else:
            base, params = self._base.estimate(w), None
        x0 = base.xy
        flags = base.flags.copy()
        bkg, noise = border_statistics(w, getattr(self._base, "border", 2))
        if background is not None:
            bkg = self._per_spot("background", background, n)
        sigma = self._base_sigma(w, base, bkg, noise, params)
        history = np.repeat(x0[None], self.passes + 1, axis=0)
        signal = np.full(n, np.nan)
        offset = np.zeros((n, 2))
        corrected = np.zeros(n, dtype=bool)
        tabulated = np.zeros(n, dtype=bool)
        todo = np.flatnonzero((flags & ~np.uint8(self.correct_flags)) == 0)
        if self.passes == 0 or todo.size == 0:
            return Correction(x0.copy(), sigma, flags, x0, history, offset, signal, bkg, corrected, tabulated)

        seidel, az = p[todo], phi[todo]
        known = None if signal_e is None else self._per_spot("signal_e", signal_e, n)[todo]
        use_table = self._table_choice(seidel, az)
        tabulated[todo] = use_table
        lim = float(self.window if self.max_correction_px is None else self.max_correction_px)
        lo, hi = -0.5, np.array([wd - 0.5, h - 0.5])
        centre = np.array([(wd - 1) / 2.0, (h - 1) / 2.0])
        m = todo.size
        start = x0[todo]
        xk = start.copy()
        alive = np.ones(m, dtype=bool)
        jac = np.broadcast_to(np.eye(2), (m, 2, 2)).copy()     # Broyden estimate of d base(model(x)) / dx
        prev_x = np.full((m, 2), np.nan)
        prev_g = np.full((m, 2), np.nan)
        off = np.zeros((m, 2))
        s_todo = np.full(m, np.nan)
        tables: dict[tuple, np.ndarray] = {}
        for k in range(self.passes):
            a = np.flatnonzero(alive)
            if a.size == 0:
                break
            need_signal = k == 0
            args = (w[todo[a]], seidel[a], az[a])
            rest = (bkg[todo[a]], noise[todo[a]], None if known is None else known[a], use_table[a], need_signal,
                    s_todo[a])
            pos = xk[a].copy()
            o_k, energy, valid = self._offsets(*args, pos, *rest, tables)
            for _ in range(RETRIES):
                # The base estimator flags a model window whose spot it loses (near the edge: a render at a
                # biased estimate adds the bias once more): take the offset halfway to the window centre,
                # where the bias of a translated spot is nearly the same; the next pass refines it.
                r = np.flatnonzero(~valid)
                if r.size == 0:
                    break
                pos[r] = 0.5 * (pos[r] + centre)
                sub = tuple(v[r] for v in args), tuple(None if v is None or np.ndim(v) == 0 else v[r] for v in rest)
                o_r, e_r, v_r = self._offsets(*sub[0], pos[r], *sub[1][:4], need_signal, sub[1][5], tables)
                o_k[r], energy[r], valid[r] = o_r, e_r, v_r
            if need_signal:
                s_todo[a] = self._signal(w[todo[a]], bkg[todo[a]], noise[todo[a]], energy) if known is None \
                    else known[a]
            g_k = pos + o_k                                     # the base estimate of the model window
            if k > 0:
                jac[a] = _broyden(jac[a], pos - prev_x[a], g_k - prev_g[a])
            new = start[a] - o_k                                # fixed point: x_{k+1} = x_0 - offset_k
            if self.update == "broyden" and k > 0:
                new = _newton_step(jac[a], pos, g_k - start[a], new)
            good = valid & np.all(np.isfinite(o_k), axis=1) & np.all(np.abs(o_k) <= lim, axis=1)
            good &= np.all(np.abs(start[a] - new) <= lim, axis=1) & np.all((new >= lo) & (new <= hi), axis=1)
            bad = a[~good]
            alive[bad] = False
            flags[todo[bad]] |= np.uint8(Flag.FALLBACK)
            history[1:, todo[bad]] = x0[todo[bad]]
            g = a[good]
            prev_x[g], prev_g[g] = pos[good], g_k[good]
            off[g] = start[g] - new[good]
            xk[g] = new[good]
            history[k + 1:, todo[g]] = new[good]
        done = todo[alive]
        corrected[done] = True
        xy = x0.copy()
        xy[done] = xk[alive]
        offset[done] = off[alive]
        signal[todo] = s_todo
        # x* solves base(model(x*)) = x_0: its covariance is J^-1 C J^-T, C the base's (diagonal) covariance.
        with np.errstate(invalid="ignore", over="ignore"):
            inv = np.linalg.inv(jac[alive])
            var = np.einsum("nij,nj->ni", inv ** 2, sigma[done] ** 2)
        sigma[done] = np.where(np.isfinite(var), np.sqrt(np.abs(var)), np.inf)
        return Correction(xy, sigma, flags, x0, history, offset, signal, bkg, corrected, tabulated)

    # ------------------------------------------------------------------------------------------
    @staticmethod
    def _per_spot(name: str, value: Any, n: int) -> np.ndarray:
        arr = np.asarray(value, dtype=np.float64)
        if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != n):
            raise ValueError(f"{name}: shape {arr.shape} must be () or ({n},) (one value per spot)")
        arr = np.array(np.broadcast_to(arr, (n,)))
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: every value must be finite")
        return arr

    def _render(self, seidel: np.ndarray, centres: np.ndarray, azimuth: np.ndarray) -> np.ndarray:
        """The model's unit windows at ``centres``: the spot model's aliasing check at every position, then
        :class:`estimator.forward.GridForward` with one grid per distinct prior (a table's positions share
        their prior's grid), whose pixels lie within about 1e-6 of the peak of the spot model's."""
        from estimator.forward import GridForward
        from simulator.optics import SamplingError

        try:
            self.model.check_sampling(seidel, centres, azimuth)
        except SamplingError as err:
            raise ValueError(f"priors: the spot model cannot represent these Seidel vectors at the positions "
                             f"of the correction: {err}") from err
        if seidel.shape[0] == 0:
            return np.empty((0, self.model.window, self.model.window))
        # One grid per prior and RENDER_CELL_PX cell of positions, centred on the cell: every pixel is then a
        # function of the prior and the position alone, whichever other spots share the call.
        cell = np.round(centres / RENDER_CELL_PX)
        keys = np.concatenate([seidel, np.asarray(azimuth, dtype=np.float64).reshape(-1, 1), cell], axis=1)
        uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        out = np.empty((seidel.shape[0], self.model.window, self.model.window))
        for lo in range(0, uniq.shape[0], RENDER_PRIORS):      # bounded memory: ~60 kB of grid per prior
            sel = (inverse >= lo) & (inverse < lo + RENDER_PRIORS)
            part = uniq[lo:lo + RENDER_PRIORS]
            forward = GridForward(self.model, part[:, :5], part[:, 5])
            forward.place(np.arange(part.shape[0]), part[:, 6:] * RENDER_CELL_PX)
            out[sel] = forward.value(inverse[sel] - lo, centres[sel])
        return out

    def _signal(self, windows: np.ndarray, bkg: np.ndarray, noise: np.ndarray, energy: np.ndarray) -> np.ndarray:
        """``S``: background-subtracted window sum (at least one sigma of it) over the model's energy."""
        npix = windows.shape[1] * windows.shape[2]
        excess = windows.sum(axis=(1, 2)) - bkg * npix
        floor = np.maximum(noise * math.sqrt(npix), 1e-12 * np.abs(windows).max(axis=(1, 2)) * npix + 1e-300)
        return np.maximum(excess, floor) / np.maximum(energy, 1e-6)

    def _model_offsets(self, seidel: np.ndarray, az: np.ndarray, pos: np.ndarray, signal: np.ndarray | None,
                       bkg: np.ndarray, windows: np.ndarray | None, noise: np.ndarray | None
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Render ``S I(prior, pos) + B`` and return ``(offset, energy, valid)``; ``S`` from the windows when
        ``signal`` is ``None``."""
        unit = self._render(seidel, pos, az)
        energy = unit.sum(axis=(1, 2))
        if signal is None:
            signal = self._signal(windows, bkg, noise, energy)
        model_windows = signal[:, None, None] * unit + bkg[:, None, None]
        result = self._base.estimate(model_windows)
        return result.xy - pos, energy, (result.flags & ~np.uint8(self.correct_flags)) == 0

    def _offsets(self, windows, seidel, az, pos, bkg, noise, known, use_table, need_signal, signal, tables):
        n = pos.shape[0]
        off = np.full((n, 2), np.nan)
        energy = np.full(n, np.nan)
        valid = np.zeros(n, dtype=bool)
        direct = np.flatnonzero(~use_table)
        if direct.size:
            if known is not None:
                s = known[direct]
            elif need_signal:
                s = None
            else:
                s = signal[direct]
            o, e, v = self._model_offsets(seidel[direct], az[direct], pos[direct], s, bkg[direct],
                                          windows[direct], noise[direct])
            off[direct], energy[direct], valid[direct] = o, e, v
        tab = np.flatnonzero(use_table)
        if tab.size:
            o, e = self._table_lookup(seidel[tab], az[tab], pos[tab], tables)
            off[tab], energy[tab] = o[:, :2], e
            valid[tab] = np.all(np.isfinite(o), axis=1) & np.isfinite(e)
        return off, energy, valid

    # ------------------------------------------------------------------------------------------
    def _prior_keys(self, seidel: np.ndarray, az: np.ndarray) -> np.ndarray:
        q = float(self.prior_quantum_rad)
        wrapped = np.mod(az, 2.0 * np.pi)
        return np.concatenate([np.round(seidel / q), np.round(wrapped / q)[:, None]], axis=1).astype(np.int64)

    def _table_choice(self, seidel: np.ndarray, az: np.ndarray) -> np.ndarray:
        if self.tabulate == "off":
            return np.zeros(seidel.shape[0], dtype=bool)
        if self.tabulate == "on":
            return np.ones(seidel.shape[0], dtype=bool)
        keys = self._prior_keys(seidel, az)
        uniq, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        inverse = inverse.reshape(-1)
        chosen = counts >= self.table_min_spots
        if self.cache and _PRIORS:
            scope = self._scope()
            chosen |= np.array([(scope, tuple(u)) in _PRIORS for u in uniq.tolist()])
        return chosen[inverse]

    def _table_lookup(self, seidel: np.ndarray, az: np.ndarray, pos: np.ndarray, tables: dict
                      ) -> tuple[np.ndarray, np.ndarray]:
        """Interpolated ``(offset_x, offset_y, energy)`` ``(n, 3)`` and energy ``(n,)`` from the tables."""
        nodes = int(self.table_phases)
        cells = np.floor(pos).astype(np.int64)
        rows_key = np.concatenate([self._prior_keys(seidel, az), cells], axis=1)
        uniq, inverse = np.unique(rows_key, axis=0, return_inverse=True)
        scope = self._scope()
        full = [(scope, tuple(u[:6]), int(u[6]), int(u[7])) for u in uniq.tolist()]
        missing = []
        for key in full:
            if key in tables:
                continue
            if self.cache and key in _TABLES:
                _TABLES.move_to_end(key)
                tables[key] = _TABLES[key]
                _STATS["hits"] += 1
            else:
                missing.append(key)
        if missing:
            self._build_tables(missing, tables)
        stacked = np.stack([tables[key] for key in full])                  # (tables, P+3, P+3, 3)
        which = inverse.reshape(-1)
        u = (pos - cells) * nodes
        i0 = np.clip(np.floor(u).astype(np.int64), 0, nodes - 1)
        t = u - i0
        wx, wy = _catmull_rom(t[:, 0]), _catmull_rom(t[:, 1])
        iy = (i0[:, 1, None] + np.arange(4))[:, :, None]
        ix = (i0[:, 0, None] + np.arange(4))[:, None, :]
        patch = stacked[which[:, None, None], iy, ix]                       # (n, 4, 4, 3)
        out = np.einsum("nj,ni,njic->nc", wy, wx, patch)
        return out, out[:, 2]

    def _build_tables(self, keys: list[tuple], tables: dict) -> None:
        nodes = int(self.table_phases)
        q = float(self.prior_quantum_rad)
        grid = (np.arange(nodes + 3) - 1.0) / nodes
        gy, gx = np.meshgrid(grid, grid, indexing="ij")
        offsets = np.stack([gx.ravel(), gy.ravel()], axis=1)               # (K, 2), row-major in (y, x)
        k_nodes = offsets.shape[0]
        seidel = np.repeat(np.array([key[1][:5] for key in keys], dtype=np.float64) * q, k_nodes, axis=0)
        az = np.repeat(np.array([key[1][5] for key in keys], dtype=np.float64) * q, k_nodes)
        cells = np.array([[key[2], key[3]] for key in keys], dtype=np.float64)
        pos = (cells[:, None, :] + offsets[None]).reshape(-1, 2)
        # The noiseless bias is invariant to the signal and background (module notes): one reference level.
        signal = np.full(pos.shape[0], 1e4)
        bkg = np.zeros(pos.shape[0])
        off, energy, valid = self._model_offsets(seidel, az, pos, signal, bkg, None, None)
        off[~valid] = np.nan
        values = np.concatenate([off, energy[:, None]], axis=1).reshape(len(keys), nodes + 3, nodes + 3, 3)
        _STATS["misses"] += len(keys)
        _STATS["renders"] += pos.shape[0]
        for key, table in zip(keys, values):
            tables[key] = table
            if self.cache and key not in _TABLES:
                _TABLES[key] = table
                _PRIORS[key[:2]] += 1
        while len(_TABLES) > CACHE_TABLES:
            old, _ = _TABLES.popitem(last=False)
            _PRIORS[old[:2]] -= 1
            if _PRIORS[old[:2]] <= 0:
                del _PRIORS[old[:2]]

    # ------------------------------------------------------------------------------------------
    def _base_sigma(self, windows: np.ndarray, base: Estimate, bkg: np.ndarray, noise: np.ndarray,
                    params: np.ndarray | None) -> np.ndarray:
        """``(B, 2)`` first-order uncertainty of the base estimate (module notes)."""
        n, h, w = windows.shape
        gain = float(self.gain_e_per_adu)
        if isinstance(self._base, GaussianFit):
            return self._gfit_sigma(windows, params, bkg, noise, gain)
        xs, ys = np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64)
        dx = xs[None, :] - base.xy[:, :1]
        dy = ys[None, :] - base.xy[:, 1:]
        out = np.full((n, 2), np.inf)
        if isinstance(self._base, AdaptiveThresholdCoG):
            # Above the threshold t = bkg + k sigma_b the weight is d - t, and the pixel variance is
            # sigma_b^2 + (d - bkg) / g = sigma_b^2 + k sigma_b / g + weight / g.
            k_sigma = self._base.k_sigma
            weights = np.maximum(windows - (bkg + k_sigma * noise)[:, None, None], 0.0)
            above = weights > 0
            const = (noise ** 2 + k_sigma * noise / gain)[:, None]
            col = const * above.sum(axis=1) + weights.sum(axis=1) / gain      # (n, w) variance per column
            row = const * above.sum(axis=2) + weights.sum(axis=2) / gain      # (n, h) per row
            total = weights.sum(axis=(1, 2))
            ok = total > 0
            safe = np.where(ok, total, 1.0)
            num = np.stack([np.einsum("bw,bw->b", col, dx ** 2), np.einsum("bh,bh->b", row, dy ** 2)], axis=1)
            # Pixels above the threshold in a single column (row) leave x (y) no first-order sensitivity (the
            # centroid is that column): that axis gets the uniform spread over one pixel, 1 / sqrt(12) px.
            spans = np.stack([(above.any(axis=1)).sum(axis=1), (above.any(axis=2)).sum(axis=1)], axis=1)
            floor = np.where(spans <= 1, 1.0 / np.sqrt(12.0), 0.0)
            out[ok] = np.maximum(np.sqrt(num[ok]) / safe[ok, None], floor[ok])
        elif isinstance(self._base, WindowedCentroid):
            excess = windows - bkg[:, None, None]
            var = noise[:, None, None] ** 2 + np.maximum(excess, 0.0) / gain
            s_win = params
            wx = np.exp(-0.5 * dx ** 2 / s_win[:, None] ** 2)
            wy = np.exp(-0.5 * dy ** 2 / s_win[:, None] ** 2)
            num_x = np.einsum("bh,bhw,bw->b", wy ** 2, var, (wx * dx) ** 2)
            num_y = np.einsum("bh,bhw,bw->b", (wy * dy) ** 2, var, wx ** 2)
            den_x = np.einsum("bh,bhw,bw->b", wy, excess, wx * (dx ** 2 / s_win[:, None] ** 2 - 1.0))
            den_y = np.einsum("bh,bhw,bw->b", wy * (dy ** 2 / s_win[:, None] ** 2 - 1.0), excess, wx)
            for k, (num, den) in enumerate(((num_x, den_x), (num_y, den_y))):
                ok = den < 0
                out[ok, k] = np.sqrt(num[ok]) / -den[ok]
        out[base.flags & np.uint8(Flag.NO_SIGNAL | Flag.INVALID) != 0] = np.inf
        return out

    def _gfit_sigma(self, windows: np.ndarray, params: np.ndarray, bkg: np.ndarray, noise: np.ndarray,
                    gain: float, chunk: int = 512) -> np.ndarray:
        """Sandwich covariance of the unweighted least-squares fit, ``H^-1 J^T V J H^-1`` (``H = J^T J``),
        with the Gaussian model's Jacobian ``J`` at the fitted parameters and the per-pixel variance ``V``
        (module notes): the fit's own ``sigma_xy`` scales ``H^-1`` by the mean squared residual, which the
        background pixels dominate, and so misses the shot noise of a bright spot."""
        n, h, w = windows.shape
        out = np.full((n, 2), np.inf)
        ok = np.flatnonzero(np.isfinite(params).all(axis=1))
        circular = self._base.shape == "circular"
        for lo in range(0, ok.size, chunk):
            idx = ok[lo:lo + chunk]
            p = params[idx]
            ex, ex_c, ex_l = gaussian_profile(p[:, 0], p[:, 2], w)
            ey, ey_c, ey_l = gaussian_profile(p[:, 1], p[:, 3], h)
            amp = p[:, 4, None]
            # Each Jacobian column is an outer product u_t (rows) x v_t (columns), as in the fit itself:
            # (x0, y0, log sx, log sy, A, b).
            u = np.stack([amp * ey, amp * ey_c, amp * ey, amp * ey_l, ey, np.ones_like(ey)], axis=1)
            v = np.stack([ex_c, ex, ex_l, ex, ex, np.ones_like(ex)], axis=1)
            var = noise[idx, None, None] ** 2 + np.maximum(windows[idx] - bkg[idx, None, None], 0.0) / gain
            hess = np.matmul(u, u.transpose(0, 2, 1)) * np.matmul(v, v.transpose(0, 2, 1))
            k = u.shape[1]
            uu = (u[:, :, None, :] * u[:, None, :, :]).reshape(idx.size, k * k, h)    # u_p u_q per row
            vv = (v[:, :, None, :] * v[:, None, :, :]).reshape(idx.size, k * k, w)    # v_p v_q per column
            meat = np.einsum("nmj,nmj->nm", np.matmul(uu, var), vv).reshape(idx.size, k, k)
            if circular:
                m = np.array([[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 1, 1, 0, 0], [0, 0, 0, 0, 1, 0],
                              [0, 0, 0, 0, 0, 1]], dtype=np.float64)
                hess, meat = m @ hess @ m.T, m @ meat @ m.T
            with np.errstate(invalid="ignore", over="ignore"):
                inv = np.linalg.pinv(hess)
                cov = inv @ meat @ inv
            v = np.diagonal(cov, axis1=1, axis2=2)[:, :2]
            out[idx] = np.where(np.isfinite(v) & (v >= 0), np.sqrt(np.abs(v)), np.inf)
        return out


#: Distinct priors whose model grids :meth:`ModelCorrected._render` keeps at once, and the size of the
#: cells of positions that share one grid (within the grid's 5 px reach of the cell's centre).
RENDER_PRIORS, RENDER_CELL_PX = 512, 8.0


@register("atcog-mc")
@dataclasses.dataclass(frozen=True)
class CorrectedATCoG(ModelCorrected):
    """The adaptive-threshold CoG (``atcog``) minus the bias of the model window at the prior
    (:class:`ModelCorrected`; options there and in ``docs/estimators.md``)."""

    base: ClassVar[str] = "atcog"


@register("windowed-mc")
@dataclasses.dataclass(frozen=True)
class CorrectedWindowed(ModelCorrected):
    """The windowed centroid (``windowed``) minus the bias of the model window at the prior
    (:class:`ModelCorrected`). Its tables default to 16 nodes per pixel: the windowed centroid's bias is
    piecewise linear in the position (its half-light radius interpolates a growth curve of pixel-centre
    distances), with kinks that 8 nodes resolve to ~1e-3 px and 16 to ~5e-4 px."""

    base: ClassVar[str] = "windowed"
    table_phases: int = 16


@register("gfit-mc")
@dataclasses.dataclass(frozen=True)
class CorrectedGaussianFit(ModelCorrected):
    """The Gaussian fit (``gfit``) minus the bias of the model window at the prior (:class:`ModelCorrected`)."""

    base: ClassVar[str] = "gfit"
