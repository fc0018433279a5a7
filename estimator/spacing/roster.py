"""Every available estimator, built for one optics and noise, and how each gets its priors.

Each estimator is built from what its class declares it uses (``Estimator.needs``,
:func:`estimator.build`): one that models the optics or the noise (``mle``: optics and read noise; the
model-corrected ``*-mc``: optics) gets them from the :class:`Optics` of the windows, every other one its
defaults. An estimator that declares :data:`estimator.AZIMUTH` (the MLE, the model-corrected ones, the
networks: those that render or convert rotated priors themselves) receives the priors in their field
frame together with ``azimuth_rad``. Every other estimator receives the five window-frame coefficients of
:func:`simulator.optics.window_frame_seidel` and no azimuth: the classic estimators ignore them, and an
estimator conditioned on five numbers then sees the window frame it was trained in. That
conversion is exact at azimuth 0 or pi; a bench frame's pointing jitter moves the azimuth a few 1e-3 rad
away from pi, which the tolerance :data:`WINDOW_FRAME_ATOL_RAD` admits (a relative coefficient error of
at most that angle, twice it for astigmatism: below the 1 % calibration error; each run records the
largest offset it snapped).

An estimator that cannot be built (a learned one without its checkpoint: ``FileNotFoundError``) is
skipped with the reason; any other construction error is raised.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

import estimator
from estimator.base import AZIMUTH, Estimator, validate_azimuth
from simulator.optics.forward import ForwardModel
from simulator.optics.pupil import WINDOW_FRAME_ATOL_RAD, window_frame_seidel

__all__ = ["Optics", "Roster", "WINDOW_FRAME_ATOL_RAD", "build_roster", "estimate_pairs", "takes_azimuth"]


Optics = ForwardModel
"""Optics and noise the windows were made with (what the model-based estimators must assume): the
:class:`simulator.optics.ForwardModel`. A bench gives ``read_noise_e`` as the effective Gaussian noise per
pixel, e- rms (read noise, plus ADC quantisation where the frame was digitised: ``sqrt(sigma_r^2 + g^2 / 12)``)
and no ``adc``."""


@dataclasses.dataclass(frozen=True)
class Roster:
    """The estimators built (name -> instance, sorted by name) and those skipped (name -> reason)."""

    estimators: dict[str, Estimator]
    skipped: dict[str, str]


def build_roster(optics: ForwardModel, only: list[str] | None = None,
                 options: dict[str, dict[str, Any]] | None = None) -> Roster:
    """Build every registered estimator (or those in ``only``) for ``optics``.

    Each is built by :func:`estimator.build` from its class's declaration ``needs``: the optics and
    numerics for one that declares ``OPTICS``, the effective read noise for ``NOISE``, its defaults
    otherwise. ``options`` adds or replaces constructor keywords per name
    (``{"net": {"checkpoint": "runs/net-ft/best.pt"}}``, the ``--option`` of ``doublespot spacing``). A name
    in ``only`` or ``options`` that is not registered raises ``ValueError`` naming it and listing the known
    ones; so do options for a name not run and a
    keyword the estimator does not take (:func:`estimator.get`). One that cannot model the windows' noise
    (``NotImplementedError``: a read noise drawn per window) is skipped with the reason.
    """
    known = estimator.names()
    wanted = known if only is None else list(only)
    extra = dict(options or {})
    unknown = [n for n in [*wanted, *extra] if n not in known]
    if unknown:
        raise ValueError(f"estimators: unknown {unknown}; known: {', '.join(known)}")
    unused = [n for n in extra if n not in wanted]
    if unused:
        raise ValueError(f"--option: {unused} not among the estimators run ({', '.join(sorted(wanted))})")
    built: dict[str, Estimator] = {}
    skipped: dict[str, str] = {}
    for name in sorted(wanted):
        kwargs: dict[str, Any] = dict(extra.get(name, {}))
        try:
            built[name] = estimator.build(name, optics, **kwargs)
        except FileNotFoundError as err:
            if "checkpoint" in extra.get(name, {}):
                raise ValueError(f"--option {name}.checkpoint: {err}") from err
            skipped[name] = f"not available: {err}"
        except NotImplementedError as err:  # the estimator cannot model these windows' noise
            skipped[name] = f"not applicable: {err}"
    return Roster(built, skipped)


def takes_azimuth(est: Estimator) -> bool:
    """Whether ``est`` handles the priors' azimuth itself (its class declares ``AZIMUTH`` in ``needs``)."""
    return AZIMUTH in type(est).needs


def estimate_pairs(est: Estimator, windows: np.ndarray, priors: np.ndarray, origins: np.ndarray,
                   azimuth_rad: Any) -> tuple[np.ndarray, np.ndarray, float]:
    """Frame positions of ``(B, H, W)`` windows with field-frame priors ``(B, 5)`` at ``azimuth_rad``.

    Returns
    -------
    xy : numpy.ndarray
        ``(B, 2)`` float64 frame ``(x, y)`` px.
    flags : numpy.ndarray
        ``(B,)`` uint8 :class:`estimator.Flag` bits.
    snapped_rad : float
        Largest azimuth offset from a multiple of pi snapped by the window-frame conversion (0 where the
        estimator took the azimuth itself).
    """
    phi = validate_azimuth(azimuth_rad, np.asarray(windows).shape[0])
    if takes_azimuth(est):
        result = est.estimate(windows, priors, origins, azimuth_rad=phi)
        return result.xy, result.flags, 0.0
    framed = window_frame_seidel(priors, phi, atol=WINDOW_FRAME_ATOL_RAD)
    snapped = float(np.max(np.abs(phi - np.round(phi / np.pi) * np.pi))) if phi.size else 0.0
    result = est.estimate(windows, framed, origins)
    return result.xy, result.flags, snapped
