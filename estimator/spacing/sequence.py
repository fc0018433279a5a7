"""One sequence of spot pairs through every estimator: positions, spacings, statistics and the bound.

Both the simulated double-spot test and the rendered bench end in :func:`evaluate_sequence`: ``F`` frames,
each with a front and a rear window (batched ``2F`` windows in the order ``front_0, rear_0, front_1, ...``),
their priors (field frame) and azimuths, their origins and the true positions.
"""
from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from estimator.base import Flag
from estimator.spacing.metrics import SpacingStats, along_axis, pair_spacing, spacing_bound, spacing_stats
from estimator.spacing.roster import Roster, estimate_pairs, takes_azimuth

__all__ = ["EstimatorRun", "SequenceResult", "evaluate_sequence"]


@dataclasses.dataclass(frozen=True)
class EstimatorRun:
    """One estimator on one sequence.

    Attributes
    ----------
    positions : numpy.ndarray
        ``(F, 2, 2)`` frame ``(x, y)`` px of ``[front, rear]``.
    along, distance : numpy.ndarray
        ``(F,)`` measured spacings, px (:func:`estimator.spacing.metrics.pair_spacing`).
    stats, distance_stats : SpacingStats
        Of ``along`` and of ``distance`` against the truth.
    flagged : int
        Windows with any :class:`estimator.Flag` bit set (out of ``2F``).
    seconds_per_spot : float
        Wall time of the estimator call over the ``2F`` windows, per window.
    snapped_azimuth_rad : float
        Largest azimuth offset snapped to the window frame for this estimator (0: it took the azimuth).
    took_azimuth : bool
        The estimator got field-frame priors with their azimuth (else five window-frame coefficients).
    """

    positions: np.ndarray
    along: np.ndarray
    distance: np.ndarray
    stats: SpacingStats
    distance_stats: SpacingStats
    flagged: int
    seconds_per_spot: float
    snapped_azimuth_rad: float
    took_azimuth: bool


@dataclasses.dataclass(frozen=True)
class SequenceResult:
    """Every estimator on one sequence, with the truth and the bound.

    Attributes
    ----------
    name : str
        Sequence label (scene name, or ``simulated-20dB``).
    priors : str
        ``"exact"`` or ``"perturbed 1%"`` (the relative calibration error), as reported.
    truth : numpy.ndarray
        ``(F, 2, 2)`` true ``[front, rear]`` positions, px.
    true_along, true_distance : numpy.ndarray
        ``(F,)`` true spacings, px.
    runs : dict
        Estimator name -> :class:`EstimatorRun`.
    skipped : dict
        Estimator name -> reason it did not run.
    bound_sigma : numpy.ndarray or None
        ``(F,)`` per-frame CRLB of the spacing along the pair axis, px.
    bound_px : float or None
        Its RMS over the frames.
    """

    name: str
    priors: str
    truth: np.ndarray
    true_along: np.ndarray
    true_distance: np.ndarray
    runs: dict[str, EstimatorRun]
    skipped: dict[str, str]
    bound_sigma: np.ndarray | None
    bound_px: float | None


def evaluate_sequence(name: str, roster: Roster, windows: np.ndarray, priors: np.ndarray, azimuth_rad: Any,
                      origins: np.ndarray, truth: np.ndarray, priors_label: str,
                      bound_cov: np.ndarray | None = None) -> SequenceResult:
    """Run every estimator of ``roster`` on a sequence and summarise its spacing.

    Parameters
    ----------
    name, priors_label : str
        Labels carried into the result.
    windows : numpy.ndarray
        ``(2F, H, W)`` windows, front and rear of each frame in turn.
    priors, azimuth_rad, origins
        ``(2F, 5)`` field-frame Seidel priors (rad), ``(2F,)`` their azimuths (rad), ``(2F, 2)`` window
        origins (frame px).
    truth : numpy.ndarray
        ``(F, 2, 2)`` true positions, px.
    bound_cov : numpy.ndarray or None
        ``(2F, 2, 2)`` CRLB covariance of each window's ``(x, y)``, px^2; ``None`` for no bound.

    Notes
    -----
    An estimator that raises ``ValueError`` on these inputs (e.g. priors outside what it accepts) is
    listed in ``skipped`` with the message rather than stopping the others.
    """
    truth = np.asarray(truth, dtype=np.float64)
    f = truth.shape[0]
    if np.asarray(windows).shape[0] != 2 * f:
        raise ValueError(f"windows: {np.asarray(windows).shape[0]} windows for {f} frames; need 2 per frame")
    axis = along_axis(truth)
    true_along, true_distance = pair_spacing(truth, axis)
    runs: dict[str, EstimatorRun] = {}
    skipped = dict(roster.skipped)
    for est_name, est in roster.estimators.items():
        t0 = time.perf_counter()
        try:
            xy, flags, snapped = estimate_pairs(est, windows, priors, origins, azimuth_rad)
        except ValueError as err:
            skipped[est_name] = f"failed on this sequence: {err}"
            continue
        seconds = (time.perf_counter() - t0) / max(1, 2 * f)
        pairs = xy.reshape(f, 2, 2)
        along, distance = pair_spacing(pairs, axis)
        runs[est_name] = EstimatorRun(
            positions=pairs, along=along, distance=distance,
            stats=spacing_stats(along, true_along), distance_stats=spacing_stats(distance, true_distance),
            flagged=int(np.count_nonzero(flags != int(Flag.OK))), seconds_per_spot=seconds,
            snapped_azimuth_rad=snapped, took_azimuth=takes_azimuth(est),
        )
    sigma, rms = (None, None)
    if bound_cov is not None:
        cov = np.asarray(bound_cov, dtype=np.float64).reshape(f, 2, 2, 2)
        sigma, rms = spacing_bound(cov[:, 0], cov[:, 1], axis)
    return SequenceResult(name, priors_label, truth, true_along, true_distance, runs, skipped, sigma, rms)
