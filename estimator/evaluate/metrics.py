"""Error statistics of position estimates against the truth and the Cramer-Rao bound, per SNR bin.

Errors are ``(B, 2)`` float64 ``(dx, dy) = estimate - truth`` in pixels (x = column). The bound of spot
``b`` is its per-axis ``(sigma_x, sigma_y)`` from :func:`estimator.bound.crlb`, and
``sigma_r = sqrt(sigma_x^2 + sigma_y^2)`` bounds the RMS distance error of an unbiased estimator; a set of
spots is compared with ``sqrt(mean(sigma_r^2))`` over the same spots, so ``rmse_over_crlb`` is 1 for an
efficient unbiased estimator and above 1 for any other.

Every function here is plain numpy; empty selections give ``None`` (JSON ``null``), never NaN.
"""
from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "SNR_EDGES_DB",
    "BOUND_MARGIN",
    "BELOW_CRLB_SIGMAS",
    "BOOTSTRAP_RESAMPLES",
    "error_summary",
    "ratio_interval",
    "snr_bin_index",
    "by_snr_bin",
    "find_below_crlb",
    "pareto_front",
]

SNR_EDGES_DB: tuple[float, ...] = (5.0, 10.0, 15.0, 20.0, 25.0, 30.0)
"""Edges of the five SNR bins (peak SNR in dB, ``simulator.detector.snr``) over the data set's 5..30 dB."""

BOUND_MARGIN = 0.025
"""How far below 1 an RMSE / CRLB ratio may fall for reasons other than chance: the shifted-Poisson
bound is above the exact Poisson-Gaussian one by at most ~2.5 % in sigma (``docs/bound-and-mle.md``)."""

BELOW_CRLB_SIGMAS = 3.0
"""A ratio counts as below the bound when it is under ``1 - BOUND_MARGIN`` by more than this many of its
standard errors for an efficient estimator."""


BOOTSTRAP_RESAMPLES = 2000
"""Resamples of the percentile bootstrap behind ``rmse_over_crlb_ci95`` (:func:`ratio_interval`)."""

_BOOTSTRAP_SEED = 0xB0075


def _check_errors(err_xy: Any, sigma_xy: Any) -> tuple[np.ndarray, np.ndarray]:
    err = np.asarray(err_xy, dtype=np.float64)
    sig = np.asarray(sigma_xy, dtype=np.float64)
    if err.ndim != 2 or err.shape[1] != 2:
        raise ValueError(f"err_xy: shape {err.shape} must be (B, 2) (dx, dy in px)")
    if sig.shape != err.shape:
        raise ValueError(f"sigma_xy: shape {sig.shape} must equal err_xy's {err.shape} (per-axis bound in px)")
    return err, sig


def error_summary(err_xy: Any, sigma_xy: Any) -> dict[str, Any]:
    """Accuracy statistics of a set of spots against their bound.

    Parameters
    ----------
    err_xy : array_like
        ``(B, 2)`` errors ``estimate - truth`` in px.
    sigma_xy : array_like
        ``(B, 2)`` per-axis Cramer-Rao bound of the same spots in px.

    Returns
    -------
    dict
        ``n``; ``rmse_px = sqrt(mean(dx^2 + dy^2))``; ``rmse_x_px``, ``rmse_y_px``; ``median_err_px`` and
        ``p95_err_px`` of the distance ``|e|`` (numpy's linear quantile); ``bias_x_px``, ``bias_y_px``
        (mean errors); ``crlb_px = sqrt(mean(sigma_r^2))``; ``rmse_over_crlb``; ``rmse_over_crlb_se``, the
        standard error of that ratio for an efficient unbiased estimator with Gaussian errors
        (``Var |e|^2 = 2 (sigma_x^4 + sigma_y^4)``, delta method). Values are ``None`` when ``B = 0``; the
        ratio is ``None`` where the bound is infinite (a spot whose position is not identifiable);
        ``rmse_over_crlb_ci95``, the 95 % percentile-bootstrap interval of the ratio over these spots
        (:func:`ratio_interval`; ``None`` below two spots).
    """
    err, sig = _check_errors(err_xy, sigma_xy)
    n = err.shape[0]
    keys = ("rmse_px", "rmse_x_px", "rmse_y_px", "median_err_px", "p95_err_px", "bias_x_px", "bias_y_px",
            "crlb_px", "rmse_over_crlb", "rmse_over_crlb_se", "rmse_over_crlb_ci95")
    out: dict[str, Any] = {"n": int(n), **{k: None for k in keys}}
    if n == 0:
        return out
    e2 = (err ** 2).sum(axis=1)
    dist = np.sqrt(e2)
    s2 = (sig ** 2).sum(axis=1)
    mse, bound2 = float(e2.mean()), float(s2.mean())
    out.update({
        "rmse_px": float(np.sqrt(mse)),
        "rmse_x_px": float(np.sqrt(np.mean(err[:, 0] ** 2))),
        "rmse_y_px": float(np.sqrt(np.mean(err[:, 1] ** 2))),
        "median_err_px": float(np.median(dist)),
        "p95_err_px": float(np.quantile(dist, 0.95)),
        "bias_x_px": float(err[:, 0].mean()),
        "bias_y_px": float(err[:, 1].mean()),
        "crlb_px": float(np.sqrt(bound2)),
    })
    if np.isfinite(bound2) and bound2 > 0:
        out["rmse_over_crlb"] = float(np.sqrt(mse / bound2))
        out["rmse_over_crlb_se"] = 0.5 * float(np.sqrt(2.0 * (sig ** 4).sum()) / s2.sum())
        out["rmse_over_crlb_ci95"] = ratio_interval(e2, s2)
    return out


def ratio_interval(e2: Any, s2: Any, resamples: int = BOOTSTRAP_RESAMPLES,
                   level: float = 0.95) -> list[float] | None:
    """Percentile-bootstrap interval ``[lo, hi]`` of ``sqrt(mean(e2) / mean(s2))`` over the spots.

    Unlike ``rmse_over_crlb_se`` (the scatter an efficient estimator with Gaussian errors would show), this
    is the scatter of the measured ratio itself: the spots are drawn with replacement ``resamples`` times,
    each spot's squared error ``e2`` with its own bound ``s2``, so a ratio carried by a few large misses gets
    the wide interval it has. The draws come from a generator seeded by a fixed constant and the number of
    spots, so the interval is the same on every run and machine. ``None`` for fewer than two spots or a
    non-finite or zero bound.

    Parameters
    ----------
    e2, s2 : array_like
        ``(B,)`` squared distance errors ``dx^2 + dy^2`` and bounds ``sigma_x^2 + sigma_y^2`` (px^2).
    """
    e2 = np.asarray(e2, dtype=np.float64)
    s2 = np.asarray(s2, dtype=np.float64)
    if e2.ndim != 1 or s2.shape != e2.shape:
        raise ValueError(f"e2, s2: shapes {e2.shape}, {s2.shape} must be equal (B,)")
    if not (isinstance(resamples, int) and resamples >= 10):
        raise ValueError(f"resamples: {resamples!r} must be an int >= 10")
    if not 0 < level < 1:
        raise ValueError(f"level: {level!r} must be in (0, 1)")
    n = e2.size
    if n < 2 or not np.all(np.isfinite(s2)) or not s2.sum() > 0:
        return None
    rng = np.random.default_rng([_BOOTSTRAP_SEED, n])
    chunk = max(1, 4_000_000 // n)  # bounds the (chunk, n) index array to ~32 MB
    ratios = []
    for start in range(0, resamples, chunk):
        idx = rng.integers(0, n, size=(min(chunk, resamples - start), n))
        ratios.append(np.sqrt(e2[idx].mean(axis=1) / s2[idx].mean(axis=1)))
    lo, hi = np.quantile(np.concatenate(ratios), [(1 - level) / 2, (1 + level) / 2])
    return [float(lo), float(hi)]


def snr_bin_index(snr_db: Any, edges: tuple[float, ...] = SNR_EDGES_DB) -> np.ndarray:
    """Bin of each spot, ``(B,)`` int in ``[0, len(edges) - 2]``.

    Bin ``k`` holds ``edges[k] <= snr < edges[k + 1]``, the last one including its upper edge. A value
    below the first edge goes to the first bin and one above the last edge to the last bin, so every spot
    lies in exactly one bin (:func:`by_snr_bin` reports how many were outside the nominal range).

    Raises
    ------
    ValueError
        If ``edges`` are not strictly increasing (at least two) or an SNR is not finite.
    """
    e = np.asarray(edges, dtype=np.float64)
    if e.ndim != 1 or e.size < 2 or not np.all(np.diff(e) > 0) or not np.all(np.isfinite(e)):
        raise ValueError(f"edges: {tuple(edges)!r} must be at least two finite, strictly increasing values (dB)")
    snr = np.asarray(snr_db, dtype=np.float64)
    if snr.ndim != 1:
        raise ValueError(f"snr_db: shape {snr.shape} must be (B,)")
    if not np.all(np.isfinite(snr)):
        k = int(np.argmax(~np.isfinite(snr)))
        raise ValueError(f"snr_db: entry {k} is {snr[k]!r}; every SNR must be finite")
    # Interior edges only: values outside [edges[0], edges[-1]] fall into the end bins.
    return np.searchsorted(e[1:-1], snr, side="right").astype(np.int64)


def by_snr_bin(err_xy: Any, sigma_xy: Any, snr_db: Any, edges: tuple[float, ...] = SNR_EDGES_DB) -> list[dict]:
    """:func:`error_summary` of each SNR bin (:func:`snr_bin_index`), each row with ``snr_db_lo``,
    ``snr_db_hi`` (the nominal edges, dB) and ``n_outside_range`` (spots of the row whose SNR lies
    outside the nominal edges: only in the end bins)."""
    err, sig = _check_errors(err_xy, sigma_xy)
    snr = np.asarray(snr_db, dtype=np.float64)
    if snr.shape != (err.shape[0],):
        raise ValueError(f"snr_db: shape {snr.shape} must be ({err.shape[0]},) (one SNR per spot)")
    idx = snr_bin_index(snr, edges)
    outside = (snr < edges[0]) | (snr > edges[-1])
    rows = []
    for k in range(len(edges) - 1):
        sel = idx == k
        row = {"snr_db_lo": float(edges[k]), "snr_db_hi": float(edges[k + 1])}
        row.update(error_summary(err[sel], sig[sel]))
        row["n_outside_range"] = int(np.count_nonzero(sel & outside))
        rows.append(row)
    return rows


def find_below_crlb(rows: list[dict], where: str, sigmas: float = BELOW_CRLB_SIGMAS,
                    margin: float = BOUND_MARGIN) -> list[dict]:
    """Rows whose RMSE lies significantly below the Cramer-Rao bound: a bug to find, never a result.

    A row is below the bound when ``rmse_over_crlb < 1 - margin - sigmas * rmse_over_crlb_se``: an
    efficient estimator's ratio scatters around 1 with the standard error of :func:`error_summary`, and
    the shifted-Poisson bound exceeds the exact one by at most ``margin``. Such a ratio means truth leaked
    into the estimate, the bound was computed for other optics or noise than the data, or the errors were
    computed against the wrong reference.

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`error_summary` / :func:`by_snr_bin` (rows without a ratio are skipped).
    where : str
        Label of the rows' origin (estimator and condition), copied into each finding.

    Returns
    -------
    list of dict
        One ``{"where", "snr_db_lo", "snr_db_hi", "n", "rmse_px", "crlb_px", "rmse_over_crlb",
        "rmse_over_crlb_se", "threshold"}`` per offending row (SNR edges ``None`` for an overall row).
    """
    if not (np.isfinite(sigmas) and sigmas >= 0):
        raise ValueError(f"sigmas: {sigmas!r} must be finite and >= 0")
    if not (np.isfinite(margin) and 0 <= margin < 1):
        raise ValueError(f"margin: {margin!r} must be in [0, 1)")
    found = []
    for row in rows:
        ratio, se = row.get("rmse_over_crlb"), row.get("rmse_over_crlb_se")
        if ratio is None or se is None:
            continue
        threshold = 1.0 - margin - sigmas * se
        if ratio < threshold:
            found.append({"where": where, "snr_db_lo": row.get("snr_db_lo"), "snr_db_hi": row.get("snr_db_hi"),
                          "n": row["n"], "rmse_px": row["rmse_px"], "crlb_px": row["crlb_px"],
                          "rmse_over_crlb": ratio, "rmse_over_crlb_se": se, "threshold": threshold})
    return found


def pareto_front(points: dict[str, tuple[float, float]]) -> list[str]:
    """Names of the points no other point dominates, sorted by increasing time.

    Parameters
    ----------
    points : dict
        ``name -> (error, time)``; lower is better on both (e.g. RMSE in px and microseconds per spot).
        A point is dominated when another is no worse on both and strictly better on one. Points with a
        non-finite coordinate are never on the front.
    """
    finite = {k: (float(e), float(t)) for k, (e, t) in points.items() if np.isfinite(e) and np.isfinite(t)}
    front = []
    for name, (e, t) in finite.items():
        dominated = any((e2 <= e and t2 <= t) and (e2 < e or t2 < t) for other, (e2, t2) in finite.items()
                        if other != name)
        if not dominated:
            front.append(name)
    return sorted(front, key=lambda k: (finite[k][1], finite[k][0]))


def coverage_1sigma(err_xy: Any, est_sigma_xy: Any) -> float | None:
    """Fraction of per-axis errors within the estimator's own one-sigma, ``|e_k| <= sigma_k`` over both
    axes of every spot (0.683 for calibrated Gaussian errors); ``None`` for no spots. Spots whose sigma is
    infinite (no signal) count as covered: they claim nothing."""
    err, sig = _check_errors(err_xy, est_sigma_xy)
    if err.size == 0:
        return None
    return float(np.mean(np.abs(err) <= sig))


def snr_edges_for(snr_hi_db: float) -> tuple[float, ...]:
    """The SNR bin edges of a data set drawn up to ``snr_hi_db``: :data:`SNR_EDGES_DB` (5 dB bins, 5-30 dB),
    plus one bin from 30 dB to ``snr_hi_db`` for an extended set (e.g. 30-45 dB)."""
    if snr_hi_db > SNR_EDGES_DB[-1]:
        return SNR_EDGES_DB + (float(snr_hi_db),)
    return SNR_EDGES_DB
