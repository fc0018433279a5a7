"""The one estimator interface, its result type, its status flags and the registry of estimators by name.

Every estimator localizes spots in a batch of windows cut from a frame::

    xy = est(windows, priors=None, origins=None, azimuth_rad=None)   # (B, 2) float64, frame pixels
    result = est.estimate(windows, priors, origins, azimuth_rad=None)  # Estimate(xy, sigma_xy, flags)

Conventions
-----------
- ``windows`` is ``(B, H, W)``, indexed ``[spot, row, col]``; any real dtype, converted to float64 before
  any coordinate sum.
- ``priors`` is ``(B, 5)`` Seidel coefficients in radians ``[S1 spherical, S2 coma, S3 astigmatism,
  S4 defocus, S5 tilt]`` or ``None``; estimators that make no use of them still validate them.
- ``origins`` is ``(B, 2)``, the frame-pixel ``(x, y)`` of window pixel ``[0, 0]`` (default zeros).
- ``azimuth_rad`` (keyword only) is ``(B,)`` (or a scalar for every spot), radians: the azimuth of the
  priors' aberration frame, i.e. the angle from the window's +x axis to the direction ``t = 0`` of the
  pupil phase (the field radius of the spot's field point, ``calibration_priors(...).azimuth_rad``).
  ``None`` means 0: the priors are given in the window's own axes, as in the synthetic data set.
  Estimators that evaluate the spot model (``mle``) rotate the model by it; those that take no priors
  ignore it; one conditioned on five window-frame numbers converts with :func:`window_frame_seidel`.
- Positions are ``(x, y)`` in frame pixels, x = column, y = row, pixel centres at integers. Estimators
  work in window coordinates and add the origin last, so a window at the corner of a 2048 x 2048 frame
  gives its local answer plus the origin, exact to the float64 rounding of that one addition (~1e-13 px).

What an estimator uses
----------------------
Each estimator class declares in :attr:`Estimator.needs` what it uses besides the windows, as a frozenset
of :data:`PRIORS` (its answer depends on the Seidel priors), :data:`AZIMUTH` (it takes priors in their
field frame together with ``azimuth_rad`` and handles the rotation itself; every other estimator is given
window-frame priors), :data:`OPTICS` (it models the spot: it is built with the optics and numerics of the
:class:`simulator.optics.ForwardModel` that made the windows) and :data:`NOISE` (it models the noise: it
is built with that model's effective read noise). :meth:`Estimator.from_forward` and :func:`build` build
an estimator for a forward model from these declarations alone, so the evaluation runner and the spacing
roster need no per-name rule.

Registry
--------
Each estimator's own module registers its class with ``@register("name")``. :func:`get` and :func:`names`
import the modules listed in :data:`PROVIDER_MODULES` on first use, so ``import estimator`` stays light
(numpy only) and a provider that does not exist yet is simply absent.
"""
from __future__ import annotations

import abc
import dataclasses
import enum
import importlib
from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

import numpy as np

from simulator.optics.pupil import validate_azimuth, window_frame_seidel

__all__ = [
    "AZIMUTH",
    "Estimate",
    "Estimator",
    "Flag",
    "NEEDS",
    "NOISE",
    "OPTICS",
    "PRIORS",
    "PROVIDER_MODULES",
    "build",
    "get",
    "names",
    "needs_of",
    "register",
    "validate_azimuth",
    "validate_inputs",
    "window_frame_seidel",
]

PRIORS = "priors"
"""``Estimator.needs``: the answer depends on the Seidel priors."""
AZIMUTH = "azimuth"
"""``Estimator.needs``: takes field-frame priors with their ``azimuth_rad`` (handles the rotation itself)."""
OPTICS = "optics"
"""``Estimator.needs``: built with the forward model's optics and numerics (it evaluates the spot model)."""
NOISE = "noise"
"""``Estimator.needs``: built with the forward model's effective read noise (it models the noise)."""
NEEDS: frozenset[str] = frozenset({PRIORS, AZIMUTH, OPTICS, NOISE})
"""Every declaration an estimator may make."""

PROVIDER_MODULES: tuple[str, ...] = (
    "estimator.classic",
    "estimator.gfit",
    "estimator.windowed",
    "estimator.mle",
    "estimator.corrected",
    "estimator.net",
)
"""Modules imported on the first :func:`get` / :func:`names`; a missing one is skipped, any other error raises."""

N_SEIDEL = 5


class Flag(enum.IntFlag):
    """Per-spot status bits of an :class:`Estimate` (``flags`` is a ``uint8`` array of these bits).

    Attributes
    ----------
    OK
        No remark.
    NO_SIGNAL
        The window holds no positive weight (all zero, constant, all below threshold, or a non-positive
        total); the position returned is the window centre ``((W - 1) / 2, (H - 1) / 2)``. The MLE also
        sets it on a converged fit whose flux is below its detection threshold and then keeps the fitted
        position and its sigma (``estimator.mle``); on a window without signal it returns the centre.
        ``net`` sets it where its thresholded start finds no pixel above the threshold and keeps the
        network's position and sigma (the centre, sigma inf, only for a constant window).
    FALLBACK
        An iterative estimator diverged, left the window or produced an unphysical model; the position
        returned is its start (a centre of gravity).
    NOT_CONVERGED
        An iterative estimator hit its iteration limit; the last iterate is returned.
    OUTSIDE_WINDOW
        The position lies outside the window's pixel area ``[-0.5, W - 0.5] x [-0.5, H - 0.5]``
        (possible only with negative weights, e.g. background-subtracted noise).
    INVALID
        The estimator produced a non-finite value; the window centre is returned instead. This is a
        guard: no estimator of this package is known to raise it.
    OUT_OF_RANGE
        The window or its prior lies outside the range a learned estimator was trained on (its
        documented training range: Seidel coefficients, signal, background and noise levels); the
        estimate is returned but is an extrapolation.
    TRUNCATED
        A model-based estimator's fitted spot keeps too little of its light inside the window (the
        threshold is the estimator's own, documented with it): the fit rests on the spot's wings and
        its uncertainty cannot be trusted.
    MISFIT
        A model-based estimator's fit does not describe the window: its goodness of fit (the deviance of
        the likelihood) lies beyond what noise explains (threshold documented with the estimator). A
        wrong local maximum, a saturated or foreign spot, wrong priors or wrong optics; the estimate is
        returned, its uncertainty cannot be trusted.
    """

    OK = 0
    NO_SIGNAL = 1
    FALLBACK = 2
    NOT_CONVERGED = 4
    OUTSIDE_WINDOW = 8
    INVALID = 16
    OUT_OF_RANGE = 32
    TRUNCATED = 64
    MISFIT = 128


@dataclasses.dataclass(frozen=True)
class Estimate:
    """Result of :meth:`Estimator.estimate` for a batch of ``B`` spots.

    Attributes
    ----------
    xy : numpy.ndarray
        ``(B, 2)`` float64 positions ``(x, y)`` in frame pixels, x = column.
    sigma_xy : numpy.ndarray or None
        ``(B, 2)`` float64 one-sigma uncertainty of ``x`` and ``y`` in pixels, or ``None`` where the
        estimator gives none.
    flags : numpy.ndarray
        ``(B,)`` uint8 bit set of :class:`Flag` values.
    """

    xy: np.ndarray
    sigma_xy: np.ndarray | None
    flags: np.ndarray

    def count(self, flag: Flag) -> int:
        """Number of spots whose flags contain every bit of ``flag``."""
        return int(np.count_nonzero((self.flags & int(flag)) == int(flag)))


def _as_float64_windows(windows: Any) -> np.ndarray:
    arr = np.asarray(windows)
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"windows: dtype {arr.dtype} is not a real number type (allowed: float, int, uint)")
    if arr.ndim != 3:
        raise ValueError(f"windows: shape {arr.shape} must be (B, H, W)")
    if arr.shape[1] < 3 or arr.shape[2] < 3:
        raise ValueError(f"windows: window size {arr.shape[1:]} must be at least 3 x 3 pixels")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    bad = ~np.isfinite(arr)
    if bad.any():
        b, r, c = np.argwhere(bad)[0]
        raise ValueError(
            f"windows: pixel [{b}, {r}, {c}] is {arr[b, r, c]!r}; every pixel must be finite "
            f"({int(bad.sum())} non-finite pixels in all)"
        )
    return arr


def _as_rows(value: Any, name: str, n_rows: int, n_cols: int, meaning: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (n_rows, n_cols):
        raise ValueError(f"{name}: shape {arr.shape} must be ({n_rows}, {n_cols}) ({meaning})")
    bad = ~np.isfinite(arr)
    if bad.any():
        b, k = np.argwhere(bad)[0]
        raise ValueError(f"{name}: entry [{b}, {k}] is {arr[b, k]!r}; every entry must be finite")
    return arr


def validate_inputs(
    windows: Any, priors: Any = None, origins: Any = None
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Check and convert the arguments of the estimator interface.

    Parameters
    ----------
    windows : array_like
        ``(B, H, W)`` real pixel values, ``H, W >= 3``, all finite.
    priors : array_like or None
        ``(B, 5)`` finite Seidel coefficients in radians.
    origins : array_like or None
        ``(B, 2)`` finite frame-pixel ``(x, y)`` of window pixel ``[0, 0]``; ``None`` means zeros.

    Returns
    -------
    windows : numpy.ndarray
        ``(B, H, W)`` C-contiguous float64.
    priors : numpy.ndarray or None
        ``(B, 5)`` float64.
    origins : numpy.ndarray
        ``(B, 2)`` float64.

    Raises
    ------
    ValueError
        Naming the argument, the offending shape, dtype or entry, and what is allowed.
    """
    w = _as_float64_windows(windows)
    n = w.shape[0]
    p = None if priors is None else _as_rows(priors, "priors", n, N_SEIDEL, "Seidel S1..S5 in radians")
    o = np.zeros((n, 2)) if origins is None else _as_rows(origins, "origins", n, 2, "frame (x, y) of pixel [0, 0]")
    return w, p, o


def check_window_size(shape: tuple[int, ...], window: int) -> None:
    """``ValueError`` naming ``windows`` when ``(..., H, W)`` is not the ``window x window`` a model renders."""
    h, w = shape[-2:]
    if h != window or w != window:
        raise ValueError(f"windows: size {h} x {w} does not match the model window {window} "
                         f"(construct the estimator with window={h})")


def window_centre(shape: tuple[int, ...]) -> np.ndarray:
    """Window-pixel ``(x, y)`` of the centre of a window of shape ``(..., H, W)``: ``((W-1)/2, (H-1)/2)``."""
    return np.array([(shape[-1] - 1) / 2.0, (shape[-2] - 1) / 2.0])


class Estimator(abc.ABC):
    """Base class of every spot-position estimator.

    Subclasses implement :meth:`_estimate_local`, which sees validated float64 windows and returns
    window-pixel positions; this class validates inputs, guards against non-finite output, flags
    positions outside the window and adds the window origins. An estimator that uses the azimuth of the
    priors' aberration frame overrides :meth:`_estimate_local_at_azimuth` instead (its default ignores
    the azimuth and calls :meth:`_estimate_local`, right for every estimator that takes no priors).
    """

    name: ClassVar[str] = ""
    #: What the estimator uses besides the windows (module notes): a subset of :data:`NEEDS`. Every
    #: registered estimator declares its own; the default, nothing, is that of a plain centroid.
    needs: ClassVar[frozenset[str]] = frozenset()

    @classmethod
    def forward_options(cls, forward_model: Any) -> dict[str, Any]:
        """Constructor keywords for a :class:`simulator.optics.ForwardModel` (or its dictionary), from
        :attr:`needs`: with :data:`OPTICS` the optics and numerics (``pixels_per_lambda_f_over_d``,
        ``w0_over_r``, ``window``, ``stop``, ``numerics``), with :data:`NOISE` ``read_noise_e``, the
        effective Gaussian noise of the windows; nothing for an estimator that models neither.

        Raises
        ------
        NotImplementedError
            With :data:`NOISE`, where the windows drew their read noise one by one (``read_noise_e_range``):
            the estimator models one read noise for a whole batch.
        """
        from simulator.optics.forward import ForwardModel

        fm = ForwardModel.from_dict(forward_model)
        out: dict[str, Any] = {}
        if OPTICS in cls.needs:
            out.update(fm.optics(), numerics=fm.numerics)
        if NOISE in cls.needs:
            if fm.read_noise_e_range is not None:
                raise NotImplementedError(
                    f"{cls.name or cls.__name__}: the windows draw a read noise each (read_noise_e_range "
                    f"{list(fm.read_noise_e_range)}); the estimator models one read noise for every window")
            out["read_noise_e"] = float(fm.effective_read_noise_e)
        return out

    @classmethod
    def from_forward(cls, forward_model: Any, **options: Any) -> "Estimator":
        """The estimator for windows made by ``forward_model`` (a :class:`simulator.optics.ForwardModel` or
        its dictionary, e.g. a data set manifest's ``config``): :meth:`forward_options`, with ``options``
        added or replacing them."""
        return cls(**{**cls.forward_options(forward_model), **options})

    def __call__(self, windows: Any, priors: Any = None, origins: Any = None, *,
                 azimuth_rad: Any = None) -> np.ndarray:
        """Positions ``(B, 2)`` float64 ``(x, y)`` in frame pixels; see :meth:`estimate`."""
        return self.estimate(windows, priors, origins, azimuth_rad=azimuth_rad).xy

    def estimate(self, windows: Any, priors: Any = None, origins: Any = None, *,
                 azimuth_rad: Any = None) -> Estimate:
        """Localize every spot of a batch.

        Parameters
        ----------
        windows : array_like
            ``(B, H, W)`` pixel values (any real dtype; converted to float64), indexed ``[spot, row, col]``.
        priors : array_like or None
            ``(B, 5)`` Seidel coefficients in radians; must be finite when given.
        origins : array_like or None
            ``(B, 2)`` frame-pixel ``(x, y)`` of window pixel ``[0, 0]``; default zeros.
        azimuth_rad : float or array_like or None
            Keyword only. Scalar or ``(B,)`` finite radians, the azimuth of the priors' aberration frame
            relative to the window's +x axis (module notes); ``None`` is 0.

        Returns
        -------
        Estimate
            Frame-pixel positions, optional uncertainties and per-spot :class:`Flag` bits.
        """
        w, p, o = validate_inputs(windows, priors, origins)
        phi = validate_azimuth(azimuth_rad, w.shape[0])
        if w.shape[0] == 0:
            return Estimate(np.zeros((0, 2)), None, np.zeros(0, dtype=np.uint8))
        local = self._estimate_local_at_azimuth(w, p, phi)
        xy = np.array(local.xy, dtype=np.float64, copy=True)
        flags = np.array(local.flags, dtype=np.uint8, copy=True)
        sigma = None if local.sigma_xy is None else np.array(local.sigma_xy, dtype=np.float64, copy=True)
        bad = ~np.isfinite(xy).all(axis=1)
        if bad.any():
            xy[bad] = window_centre(w.shape)
            flags[bad] |= np.uint8(Flag.INVALID)
            if sigma is not None:
                sigma[bad] = np.inf
        h, wd = w.shape[1:]
        outside = (xy[:, 0] < -0.5) | (xy[:, 0] > wd - 0.5) | (xy[:, 1] < -0.5) | (xy[:, 1] > h - 0.5)
        flags[outside] |= np.uint8(Flag.OUTSIDE_WINDOW)
        return Estimate(xy + o, sigma, flags)

    def _estimate_local_at_azimuth(self, windows: np.ndarray, priors: np.ndarray | None,
                                   azimuth_rad: np.ndarray) -> Estimate:
        """Window-pixel estimate with the priors' azimuth ``(B,)`` float64 radians (zeros when not given).

        The default ignores the azimuth: right for estimators that take no priors.
        """
        return self._estimate_local(windows, priors)

    @abc.abstractmethod
    def _estimate_local(self, windows: np.ndarray, priors: np.ndarray | None) -> Estimate:
        """Window-pixel estimate of validated ``(B, H, W)`` float64 windows (``B >= 1``)."""


E = TypeVar("E", bound=type[Estimator])
_REGISTRY: dict[str, type[Estimator]] = {}
_discovered = False


def register(name: str) -> Callable[[E], E]:
    """Class decorator registering an :class:`Estimator` subclass under ``name`` for :func:`get`.

    Raises
    ------
    ValueError
        If ``name`` is empty or already taken by another class.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"name: {name!r} must be a non-empty string")

    def decorate(cls: E) -> E:
        if not (isinstance(cls, type) and issubclass(cls, Estimator)):
            raise ValueError(f"register({name!r}): {cls!r} is not an Estimator subclass")
        known = _REGISTRY.get(name)
        if known is not None and f"{known.__module__}.{known.__qualname__}" != f"{cls.__module__}.{cls.__qualname__}":
            raise ValueError(f"register: name {name!r} is already taken by {known.__module__}.{known.__qualname__}")
        needs = cls.needs
        if not isinstance(needs, frozenset) or not needs <= NEEDS:
            raise ValueError(f"register({name!r}): needs {needs!r} must be a frozenset of {sorted(NEEDS)}")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return decorate


def _discover() -> None:
    global _discovered
    if _discovered:
        return
    for module in PROVIDER_MODULES:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as err:
            # Only the provider itself may be missing; a missing dependency inside it is a real error.
            if err.name != module:
                raise
    _discovered = True


def names() -> list[str]:
    """Sorted names of every registered estimator (imports the provider modules on first call)."""
    _discover()
    return sorted(_REGISTRY)


def _class_of(name: str) -> type[Estimator]:
    _discover()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"name: unknown estimator {name!r}; known: {', '.join(sorted(_REGISTRY))}") from None


def needs_of(name: str) -> frozenset[str]:
    """The declaration :attr:`Estimator.needs` of the estimator registered as ``name`` (nothing is built).

    Raises
    ------
    ValueError
        If ``name`` is unknown (the message lists the known names).
    """
    return _class_of(name).needs


def build(name: str, forward_model: Any = None, **options: Any) -> Estimator:
    """The estimator registered as ``name`` for windows made by ``forward_model``.

    ``forward_model`` is a :class:`simulator.optics.ForwardModel`, its dictionary (a data set manifest's
    ``config``) or ``None`` (the estimator's own defaults, as :func:`get`). What it contributes follows
    the class's :attr:`Estimator.needs` alone (:meth:`Estimator.forward_options`); ``options`` add or
    replace constructor keywords.

    Raises
    ------
    ValueError
        As :func:`get`, for an unknown name or an option not accepted.
    NotImplementedError
        Where the estimator cannot model the forward model's noise (:meth:`Estimator.forward_options`).
    """
    cls = _class_of(name)
    derived = {} if forward_model is None else cls.forward_options(forward_model)
    return get(name, **{**derived, **options})


def get(name: str, **options: Any) -> Estimator:
    """A new estimator instance of the class registered as ``name``, built with keyword ``options``.

    Raises
    ------
    ValueError
        If ``name`` is unknown (the message lists the known names) or an option is not accepted.
    """
    cls = _class_of(name)
    try:
        return cls(**options)
    except TypeError as err:
        fields = [f.name for f in dataclasses.fields(cls)] if dataclasses.is_dataclass(cls) else []
        raise ValueError(f"options for {name!r}: {err}; accepted options: {fields}") from err
