"""The maximum-likelihood fit against the Cramer-Rao bound on a data-set split, per SNR bin.

For each prior condition (exact Seidel prior, perturbed ``S_i (1 + gamma eps)`` with ``eps ~ N(0, 1)`` per
coefficient (the paper's eq. 8), and the zero prior) the ``mle`` estimator, built from the data set's own
manifest ``config`` (the same optics, numerics and read noise that made the windows), localizes every
spot (converged: no ``FALLBACK``, ``NOT_CONVERGED`` or ``INVALID`` flag); the bound is
:func:`estimator.bound.crlb` at the truth with the true Seidel vector, signal and
background. Per SNR bin the report gives ``n``, the converged fraction, the RMSE of the converged spots
(x, y and the distance), the bound ``sqrt(mean(sigma_r^2))`` over the same spots, their ratio with its
standard error, and the fraction of converged spots whose error exceeds 5 ``sigma_r`` (a fit caught on a
side maximum of the likelihood).
"""
from __future__ import annotations

import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from estimator.base import Flag
from estimator.bound import crlb
from estimator.mle import MaximumLikelihood
from simulator.io.atomic import atomic_write_json, atomic_write_text

__all__ = ["perturb_priors", "bin_report", "evaluate_mle_vs_crlb", "write_report", "format_markdown"]

SNR_EDGES_DB: tuple[float, ...] = (5.0, 10.0, 15.0, 20.0, 25.0, 30.0)
"""Five SNR bins over the data set's 5 to 30 dB (peak SNR, ``simulator.detector.snr``)."""

GAMMAS: tuple[float, ...] = (0.05, 0.1, 0.2)


def perturb_priors(seidel: np.ndarray, gamma: float, rng: np.random.Generator) -> np.ndarray:
    """``S_i (1 + gamma eps_i)``, ``eps_i ~ N(0, 1)`` independently per spot and coefficient (rad)."""
    if not (np.isfinite(gamma) and gamma >= 0):
        raise ValueError(f"gamma: {gamma!r} must be finite and >= 0")
    s = np.asarray(seidel, dtype=np.float64)
    return s * (1.0 + gamma * rng.standard_normal(s.shape))


def bin_report(err_xy: np.ndarray, converged: np.ndarray, sigma_xy: np.ndarray, snr_db: np.ndarray,
               edges: tuple[float, ...] = SNR_EDGES_DB) -> list[dict]:
    """Per-SNR-bin statistics of window-pixel errors ``(B, 2)`` against the per-axis bound ``(B, 2)``.

    The last bin includes its upper edge. RMSE and bound use the converged spots only.
    ``rmse_over_crlb_se`` is the standard error of the ratio for an efficient unbiased estimator with
    Gaussian errors (``Var |e|^2 = 2 (sigma_x^4 + sigma_y^4)``, delta method): how far from 1 the ratio
    may fall by chance. ``rms_z`` is ``sqrt(mean(|e|^2 / sigma_r^2))``, the per-spot normalised error, 1
    for such an estimator with a standard error of at most ``sqrt(1 / (2 m))`` (not dominated by the
    spots of largest bound, as the RMSE ratio is).
    """
    sigma_r = np.hypot(sigma_xy[:, 0], sigma_xy[:, 1])
    out = []
    for k, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        inb = (snr_db >= lo) & ((snr_db < hi) if k < len(edges) - 2 else (snr_db <= hi))
        sel = inb & converged
        n, m = int(inb.sum()), int(sel.sum())
        row: dict[str, Any] = {"snr_db_lo": lo, "snr_db_hi": hi, "n": n, "n_converged": m,
                               "converged_fraction": m / n if n else float("nan")}
        if m:
            e2 = (err_xy[sel] ** 2).sum(axis=1)
            mse, bound2 = float(e2.mean()), float((sigma_r[sel] ** 2).mean())
            ratio = float(np.sqrt(mse / bound2))
            se = 0.5 * float(np.sqrt(2.0 * (sigma_xy[sel] ** 4).sum()) / (sigma_r[sel] ** 2).sum())
            row.update({
                "rmse_x_px": float(np.sqrt(np.mean(err_xy[sel, 0] ** 2))),
                "rmse_y_px": float(np.sqrt(np.mean(err_xy[sel, 1] ** 2))),
                "rmse_px": float(np.sqrt(mse)),
                "crlb_px": float(np.sqrt(bound2)),
                "rmse_over_crlb": ratio,
                "rmse_over_crlb_se": se,
                "rms_z": float(np.sqrt(np.mean(e2 / sigma_r[sel] ** 2))),
                "median_error_px": float(np.median(np.sqrt(e2))),
                "outlier_fraction": float(np.mean(np.sqrt(e2) > 5.0 * sigma_r[sel])),
            })
        out.append(row)
    return out


def evaluate_mle_vs_crlb(
    directory: str | os.PathLike,
    split: str = "test",
    n_max: int | None = None,
    gammas: tuple[float, ...] = GAMMAS,
    rng: np.random.Generator | None = None,
    estimator_options: dict | None = None,
    zero_prior: bool = True,
) -> dict:
    """Run the MLE on a data-set split under every prior condition and compare it with the bound.

    Parameters
    ----------
    directory : path
        Data set written by ``doublespot dataset`` (``manifest.json`` and shards).
    split : str
        ``"train"``, ``"val"`` or ``"test"``.
    n_max : int or None
        Use only the first ``n_max`` spots of the split (quick mode), all if ``None``.
    gammas : tuple of float
        Relative prior perturbations.
    rng : numpy.random.Generator or None
        Source of the perturbations; ``None`` means ``default_rng(0)`` (the report records it).
    estimator_options : dict or None
        Extra :class:`estimator.mle.MaximumLikelihood` options (iteration limits, tolerances).
    zero_prior : bool
        Also run with the prior set to zero.

    Returns
    -------
    dict
        ``{"conditions": {name: {"by_snr_bin": [...], "overall": {...}, "seconds_per_spot": ...}}, ...}``
        with the data set, machine and thread count; JSON-serialisable.
    """
    from simulator.dataset import load_split
    from simulator.dataset.manifest import read_manifest

    directory = Path(directory)
    manifest = read_manifest(directory)
    config = manifest["config"]
    data = load_split(directory, split)
    n = data["windows"].shape[0] if n_max is None else min(int(n_max), data["windows"].shape[0])
    data = {k: v[:n] for k, v in data.items()}
    rng = np.random.default_rng(0) if rng is None else rng
    est = MaximumLikelihood.from_dataset_config(config, **(estimator_options or {}))
    bound = crlb(data["seidel"], data["truth_xy"], data["signal_e"], data["background_e"], data["read_noise_e"],
                 model=est.model)
    sigma_xy = np.stack([bound.sigma_x, bound.sigma_y], axis=1)
    priors = {"exact": data["seidel"]}
    for g in gammas:
        priors[f"gamma={g:g}"] = perturb_priors(data["seidel"], g, rng)
    if zero_prior:
        priors["zero"] = np.zeros_like(data["seidel"])
    conditions = {}
    for name, prior in priors.items():
        t0 = time.perf_counter()
        fit = est.fit(np.asarray(data["windows"], dtype=np.float64), prior)
        seconds = time.perf_counter() - t0
        err = fit.theta[:, :2] - data["truth_xy"]
        # NO_SIGNAL spots converged (their flux is only weakly significant); they stay in the RMSE.
        failed = int(Flag.FALLBACK | Flag.NOT_CONVERGED | Flag.INVALID)
        conv = (fit.flags & failed) == 0
        conditions[name] = {
            "by_snr_bin": bin_report(err, conv, sigma_xy, data["snr_db"]),
            "overall": bin_report(err, conv, sigma_xy, data["snr_db"], edges=(SNR_EDGES_DB[0], SNR_EDGES_DB[-1]))[0],
            "seconds_per_spot": seconds / n,
            "mean_iterations": float(fit.iterations.mean()),
            "no_signal_fraction": float(np.mean((fit.flags & int(Flag.NO_SIGNAL)) != 0)),
            "flag_counts": {str(int(f)): int(c) for f, c in zip(*np.unique(fit.flags, return_counts=True))},
        }
    return {
        "dataset": {"directory": str(directory), "split": split, "n": n, "seed": manifest["seed"],
                    "config": config},
        "bound": "shifted-Poisson CRLB at the truth (estimator.bound.crlb), sqrt(mean(sigma_r^2)) per bin",
        "perturbation": "S_i (1 + gamma eps), eps ~ N(0, 1), numpy default_rng",
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "cpu_count": os.cpu_count(), "threads": _threads()},
        "conditions": conditions,
    }


def _threads() -> str:
    return ", ".join(f"{k}={os.environ[k]}" for k in ("OMP_NUM_THREADS", "DRJIT_NUM_THREADS") if k in os.environ) or "default"


def format_markdown(report: dict) -> str:
    """A Markdown table per prior condition of a report from :func:`evaluate_mle_vs_crlb`."""
    ds = report["dataset"]
    lines = [
        "# Maximum-likelihood fit against the Cramer-Rao bound",
        "",
        f"Data set `{ds['directory']}`, split `{ds['split']}`, {ds['n']} spots (seed {ds['seed']}). "
        f"Bound: {report['bound']}. Prior perturbation: {report['perturbation']}. "
        f"Machine: {report['machine']['processor']}, {report['machine']['cpu_count']} cores "
        f"(threads: {report['machine']['threads']}).",
        "",
        "RMSE and bound over the converged spots of each bin; `se` is the standard error of the ratio for an",
        "efficient estimator; `z` the RMS of the per-spot error over its own bound (1 for an efficient",
        "estimator); `out` the fraction of converged spots with an error above 5 sigma_r.",
    ]
    for name, cond in report["conditions"].items():
        lines += ["", f"## Prior: {name}", "",
                  f"{cond['seconds_per_spot'] * 1e3:.1f} ms per spot, {cond['mean_iterations']:.1f} iterations "
                  f"on average, flags {cond['flag_counts']} (bits of `estimator.Flag`: 1 NO_SIGNAL, 2 FALLBACK, "
                  f"4 NOT_CONVERGED); NO_SIGNAL spots count as converged.", "",
                  "| SNR dB | n | converged | RMSE x | RMSE y | RMSE | CRLB | RMSE/CRLB | se | z | out |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for row in cond["by_snr_bin"] + [dict(cond["overall"], snr_db_lo="all", snr_db_hi="")]:
            label = f"{row['snr_db_lo']}-{row['snr_db_hi']}" if row["snr_db_hi"] != "" else "all"
            if row["n_converged"]:
                lines.append(
                    f"| {label} | {row['n']} | {row['converged_fraction']:.3f} | {row['rmse_x_px']:.4f} | "
                    f"{row['rmse_y_px']:.4f} | {row['rmse_px']:.4f} | {row['crlb_px']:.4f} | "
                    f"{row['rmse_over_crlb']:.3f} | {row['rmse_over_crlb_se']:.3f} | {row['rms_z']:.3f} | "
                    f"{row['outlier_fraction']:.3f} |")
            else:
                lines.append(f"| {label} | {row['n']} | 0 | | | | | | | | |")
    return "\n".join(lines) + "\n"


def write_report(report: dict, stem: str | os.PathLike) -> tuple[Path, Path]:
    """Write ``stem.json`` and ``stem.md`` (atomically); return both paths."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    js, md = stem.with_suffix(".json"), stem.with_suffix(".md")
    atomic_write_json(js, report, indent=2, sort_keys=True)
    atomic_write_text(md, format_markdown(report))
    return js, md
