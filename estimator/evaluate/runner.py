"""The accuracy-versus-time evaluation of every estimator on a data-set split.

Steps of :func:`evaluate` (one fixed order):

1. Load the split (quick mode: a seeded subset) and the manifest; its ``config`` is the
   :class:`simulator.optics.ForwardModel` (spot model, numerics and noise) of the bound and of the
   estimators that declare they model the optics or the noise (``Estimator.needs``: ``mle``, ``*-mc``).
2. The Cramer-Rao bound of every spot at its truth, true Seidel vector, signal, background and read noise
   (:func:`estimator.bound.crlb` with the data set's own ``SpotModel``).
3. Every available estimator (``net*`` without a checkpoint is skipped with a note) localizes every spot
   with the true Seidel vectors as priors, timed batched after a warm-up and one spot at a time; errors
   against the truth give the overall and per-SNR-bin statistics (:mod:`estimator.evaluate.metrics`) and
   the flag counts. Every spot counts, flagged or not: an estimator answers for all of them.
4. Prior sensitivity for the estimators that declare they use priors (``PRIORS`` in ``Estimator.needs``,
   :func:`prior_users`): perturbed priors
   ``S_i (1 + gamma eps)`` (paper eq. 8, ``estimator.bound_eval.perturb_priors``) and the zero prior, on a
   seeded subset; the bound stays the one at the true Seidel vector.
5. The 18 composite aberration conditions (:mod:`estimator.evaluate.conditions`), rendered afresh.
6. ``below_crlb``: every bin or condition whose RMSE lies significantly below its bound
   (:func:`estimator.evaluate.metrics.find_below_crlb`).
"""
from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from estimator.base import PRIORS
from estimator.evaluate import metrics
from estimator.evaluate.timing import machine_info, set_threads, single_spot_rate, timed_estimate
from simulator import validate

__all__ = ["ABLATION", "ABLATION_ROBUST", "ablation_pair", "bound_at_truth", "EvaluationSettings", "EvaluationResult",
           "GAMMAS", "ablation", "build_estimators", "evaluate", "prior_users"]


def prior_users() -> tuple[str, ...]:
    """Registered estimators whose answer depends on the Seidel prior: those whose class declares
    ``PRIORS`` in ``Estimator.needs`` (``net-notoken`` among them: the robust design's takes the prior's
    tilt; a paper-design checkpoint ignores the prior and gives the same row in every column of the
    sensitivity table). Also readable as the module attribute ``PRIOR_USERS``."""
    import estimator

    return tuple(n for n in estimator.names() if PRIORS in estimator.needs_of(n))


def __getattr__(name: str) -> Any:
    if name == "PRIOR_USERS":  # computed on access: it imports every provider module
        return prior_users()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


ABLATION: tuple[str, str] = ("net-paper", "net-notoken")
"""The conditioned network and the same network trained without the condition token (the real ablation)
when ``net-notoken`` is of the paper's design: it is paired with ``net-paper``."""

ABLATION_ROBUST: tuple[str, str] = ("net", "net-notoken")
"""The pair when ``net-notoken`` is of the robust design (``--design robust --no-condition``): it is
paired with ``net``."""


def ablation_pair(ests: dict[str, Any]) -> tuple[str, str]:
    """:data:`ABLATION_ROBUST` when the ``net-notoken`` among the built estimators ``ests`` is of the robust
    design, else :data:`ABLATION`."""
    predictor = getattr(ests.get("net-notoken"), "predictor", None)
    return ABLATION_ROBUST if getattr(predictor, "design", None) == "robust" else ABLATION

GAMMAS: tuple[float, ...] = (0.05, 0.1, 0.2)
"""Relative prior perturbations of the sensitivity table (paper eq. 8)."""

_FLAG_NAMES = ("NO_SIGNAL", "FALLBACK", "NOT_CONVERGED", "OUTSIDE_WINDOW", "INVALID", "OUT_OF_RANGE", "TRUNCATED",
               "MISFIT")


@dataclasses.dataclass(frozen=True)
class EvaluationSettings:
    """What :func:`evaluate` runs.

    Parameters
    ----------
    data_dir : str
        Data set folder (``manifest.json`` and shards).
    split : str
        ``"train"``, ``"val"`` or ``"test"``.
    quick : bool
        Use a seeded subset of ``quick_n`` spots of the split (CI mode).
    quick_n : int
        Subset size in quick mode, >= 1.
    estimators : tuple of str or None
        Names to run (``None``: every registered one).
    options : dict
        Per-estimator constructor options, ``{name: {key: value}}`` (e.g. ``{"net": {"checkpoint": p}}``).
    threads : int or None
        torch and Dr.Jit threads (``None``: their defaults).
    seed : int
        Seed of the quick subset, the sensitivity subset, the prior perturbations and the condition spots.
    sensitivity_n : int
        Spots of the prior-sensitivity subset (all of the split's spots if fewer), >= 1.
    conditions_n : int
        Spots rendered per aberration condition, >= 0 (0 skips the conditions).
    conditions_seed : int
        Data set seed of the condition spots (sample ``i`` of condition ``k`` uses
        ``SeedSequence([conditions_seed, k * conditions_n + i])``), apart from the data set's own seed.
    single_n : int
        At most this many single-spot calls per estimator for ``spots_per_s_single``, >= 1.
    single_budget_s : float
        Wall seconds allowed per estimator for the single-spot timing, > 0.
    """

    data_dir: str
    split: str = "test"
    quick: bool = False
    quick_n: int = 300
    estimators: tuple[str, ...] | None = None
    options: dict = dataclasses.field(default_factory=dict)
    threads: int | None = None
    seed: int = 0
    sensitivity_n: int = 2000
    conditions_n: int = 200
    conditions_seed: int = 1000
    single_n: int = 200
    single_budget_s: float = 10.0

    def __post_init__(self) -> None:
        validate.choice("split", self.split, ("train", "val", "test"))
        for name, lo in (("quick_n", 1), ("sensitivity_n", 1), ("conditions_n", 0), ("single_n", 1), ("seed", 0),
                         ("conditions_seed", 0)):
            validate.integer(name, getattr(self, name), lo)
        validate.number("single_budget_s", self.single_budget_s, 0.0, low_open=True)


@dataclasses.dataclass(frozen=True)
class EvaluationResult:
    """The report and the arrays the figures need.

    Attributes
    ----------
    report : dict
        The JSON-serialisable report (``accuracy-vs-time.json``).
    errors : dict
        ``name -> (B, 2)`` float64 errors ``estimate - truth`` in px on the evaluated split.
    snr_db : numpy.ndarray
        ``(B,)`` SNR of those spots.
    sigma_xy : numpy.ndarray
        ``(B, 2)`` per-axis bound of those spots, px.
    """

    report: dict
    errors: dict
    snr_db: np.ndarray
    sigma_xy: np.ndarray


def build_estimators(names: list[str] | tuple[str, ...] | None, config: Any, options: dict | None = None
                     ) -> tuple[dict[str, Any], dict[str, str]]:
    """Construct the estimators to run.

    Every estimator is built by :func:`estimator.build` for the forward model of the manifest's ``config``
    (a dictionary, or a :class:`simulator.optics.ForwardModel`): from its class's declaration ``needs``,
    one that models the optics or the noise (``mle``, ``*-mc``) gets the data's own, the others their
    defaults; ``options`` add or replace keywords. A missing checkpoint (``FileNotFoundError``) skips that
    estimator, and so does a noise the estimator cannot model (``NotImplementedError``).

    Returns
    -------
    estimators : dict
        ``name -> Estimator`` in the order asked.
    skipped : dict
        ``name -> reason``.

    Raises
    ------
    ValueError
        For an unknown name (listing the known ones) or options an estimator rejects.
    """
    import estimator

    options = options or {}
    known = estimator.names()
    chosen = list(known) if names is None else list(names)
    unknown = [n for n in chosen if n not in known] + [n for n in options if n not in known]
    if unknown:
        raise ValueError(f"estimators: unknown {unknown}; known: {', '.join(known)}")
    unused = [n for n in options if n not in chosen]
    if unused:
        raise ValueError(f"options for {unused}: not among the estimators run ({', '.join(chosen)}); an option "
                         "would be ignored")
    built, skipped = {}, {}
    for name in chosen:
        opts = dict(options.get(name, {}))
        try:
            built[name] = estimator.build(name, config, **opts)
        except (FileNotFoundError, NotImplementedError) as err:  # no checkpoint; a noise it cannot model
            skipped[name] = str(err)
    return built, skipped


def _subset(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    return np.arange(n) if k >= n else np.sort(rng.choice(n, size=k, replace=False))


def _flag_counts(flags: np.ndarray) -> dict[str, int]:
    from estimator.base import Flag

    out = {name.lower(): int(np.count_nonzero(flags & int(Flag[name]))) for name in _FLAG_NAMES}
    out["any"] = int(np.count_nonzero(flags))
    return out


def bound_at_truth(data: dict[str, np.ndarray], model: Any, chunk: int = 1000) -> np.ndarray:
    """``(B, 2)`` per-axis Cramer-Rao bound (px) of a split's spots at their truth (``data``: the arrays of
    :func:`simulator.dataset.load_split`; ``model``: the spot model that made them), in chunks of ``chunk``
    spots (the Jacobian holds ``2 W^2`` floats per spot)."""
    from estimator.bound import crlb

    n = data["seidel"].shape[0]
    out = np.empty((n, 2))
    for lo in range(0, n, chunk):
        sl = slice(lo, lo + chunk)
        azimuth = None if data.get("azimuth_rad") is None else data["azimuth_rad"][sl]
        b = crlb(data["seidel"][sl], data["truth_xy"][sl], data["signal_e"][sl], data["background_e"][sl],
                 data["read_noise_e"][sl], model=model, azimuth_rad=azimuth)
        out[sl] = np.stack([b.sigma_x, b.sigma_y], axis=1)
    return out


def _accuracy(err: np.ndarray, sigma_xy: np.ndarray, snr_db: np.ndarray,
              est_sigma: np.ndarray | None = None, edges: tuple[float, ...] = metrics.SNR_EDGES_DB) -> dict[str, Any]:
    """Overall and per-SNR-bin statistics; with the estimator's own ``est_sigma`` also ``coverage_1sigma``
    (overall, and in every bin row)."""
    overall = metrics.error_summary(err, sigma_xy)
    bins = metrics.by_snr_bin(err, sigma_xy, snr_db, edges)
    if est_sigma is not None:
        overall["coverage_1sigma"] = metrics.coverage_1sigma(err, est_sigma)
        idx = metrics.snr_bin_index(snr_db, edges)
        for k, row in enumerate(bins):
            row["coverage_1sigma"] = metrics.coverage_1sigma(err[idx == k], est_sigma[idx == k])
    return {**overall, "by_snr_bin": bins}


def evaluate(settings: EvaluationSettings, command: str = "",
             log: Callable[[str], None] = print) -> EvaluationResult:
    """Run the evaluation (module notes) and return the report with the arrays for the figures.

    Parameters
    ----------
    settings : EvaluationSettings
        What to run.
    command : str
        The command line, recorded in the report.
    log : callable
        Receives one line per step (progress and warnings).
    """
    from estimator.bound_eval import perturb_priors
    from estimator.evaluate.conditions import CONDITIONS, dataset_config, render_conditions
    from simulator.dataset import load_split
    from simulator.dataset.generate import spot_model
    from simulator.dataset.model import Dataset

    t_start = time.perf_counter()
    set_threads(settings.threads)
    directory = Path(settings.data_dir)
    dataset = Dataset.open(directory)  # a data set folder whose generation finished
    if not dataset.manifest.config:
        raise ValueError(f"data_dir: {str(dataset.manifest_path)!r} has no 'config' (spot model and noise "
                         "settings): evaluate a set made by `doublespot dataset`")
    config = dict(dataset.manifest.config)
    ds_config = dataset_config(config)
    model = spot_model(ds_config)
    load0 = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    # Names and options first: an unknown estimator or a bad option is reported before any long work.
    ests, skipped = build_estimators(settings.estimators, config, settings.options)
    pair = ablation_pair(ests)

    full = load_split(directory, settings.split)  # only the manifest's shards, each checked by sha256
    n_split = full["windows"].shape[0]
    keep = _subset(n_split, settings.quick_n, np.random.default_rng([settings.seed, 1])) if settings.quick \
        else np.arange(n_split)
    data = {k: v[keep] for k, v in full.items()}
    n = keep.size
    log(f"data: {directory} split {settings.split}: {n} of {n_split} spots")

    t0 = time.perf_counter()
    sigma_xy = bound_at_truth(data, model)
    log(f"bound: {n} spots in {time.perf_counter() - t0:.1f} s")

    for name, reason in skipped.items():
        log(f"skip {name}: {reason}")
    windows, truth, seidel, snr = data["windows"], data["truth_xy"], data["seidel"], data["snr_db"]
    azimuth = data.get("azimuth_rad")
    edges = metrics.snr_edges_for(float(ds_config.snr_db_range[1]))

    results: dict[str, Any] = {}
    errors: dict[str, np.ndarray] = {}
    for name, est in list(ests.items()):
        try:
            result, seconds = timed_estimate(est, windows, seidel, azimuth_rad=azimuth)
        except ValueError as err:
            if azimuth is None or "azimuth_rad" not in str(err):
                raise
            # An estimator conditioned on five window-frame numbers (net-paper, net-notoken) cannot take
            # spots at arbitrary field azimuths: reported as skipped, not as an error of the run.
            skipped[name] = f"cannot take this data set's field azimuths: {err}"
            del ests[name]
            log(f"skip {name}: {skipped[name]}")
            continue
        err = result.xy - truth
        errors[name] = err
        single = single_spot_rate(est, windows, seidel, settings.single_n, settings.single_budget_s)
        row = _accuracy(err, sigma_xy, snr, result.sigma_xy, edges)
        row.update({"spots_per_s": n / seconds, "us_per_spot": 1e6 * seconds / n, "batch_seconds": seconds,
                    **single, "flags": _flag_counts(result.flags), "options": _jsonable(settings.options.get(name, {}))})
        results[name] = row
        log(f"{name}: RMSE {_fmt(row['rmse_px'], 4)} px, RMSE/CRLB {_fmt(row['rmse_over_crlb'], 3)}, "
            f"{row['spots_per_s']:.0f} spots/s batched, {_fmt(single['spots_per_s_single'], 0)} single")

    sensitivity = _prior_sensitivity(ests, data, sigma_xy, settings, perturb_priors, log, edges)
    conditions = _conditions(ests, ds_config, model, settings, render_conditions, CONDITIONS, log)

    below = []
    for name, row in results.items():
        below += metrics.find_below_crlb([row], f"{name}: {settings.split} overall")
        below += metrics.find_below_crlb(row["by_snr_bin"], f"{name}: {settings.split}")
    for cond in conditions.get("conditions", []):
        for name, row in cond["estimators"].items():
            below += metrics.find_below_crlb([row], f"{name}: condition {cond['name']!r}")

    front = metrics.pareto_front({k: (v["rmse_px"], v["us_per_spot"]) for k, v in results.items()})
    machine = machine_info()
    machine["load_average_start"] = load0
    report = {
        "format": "doublespot-accuracy-vs-time/1",
        "command": command,
        "data": {"dir": str(directory), "manifest_sha256": dataset.manifest_sha256,
                 "split": settings.split, "n": int(n), "n_split": int(n_split), "quick": settings.quick,
                 "subset_seed": settings.seed if settings.quick else None, "config": config},
        "machine": machine,
        "threads": settings.threads,
        "priors": "true Seidel vectors of each spot (exact prior)",
        "bound": "shifted-Poisson CRLB of (x, y, flux, background) at the truth (estimator.bound.crlb), "
                 "crlb_px = sqrt(mean(sigma_x^2 + sigma_y^2)) over the same spots",
        "snr_edges_db": list(edges),
        "below_crlb_rule": {"margin": metrics.BOUND_MARGIN, "sigmas": metrics.BELOW_CRLB_SIGMAS},
        "estimators": results,
        "skipped": skipped,
        "pareto_front": front,
        "prior_sensitivity": sensitivity,
        "conditions": conditions,
        "ablation": ablation(results, sensitivity, pair),
        "below_crlb": below,
        "wall_seconds": time.perf_counter() - t_start,
    }
    for item in below:
        log(f"WARNING: BELOW THE CRAMER-RAO BOUND (a bug, not a result): {item['where']} "
            f"SNR {item['snr_db_lo']}..{item['snr_db_hi']} dB: RMSE/CRLB {item['rmse_over_crlb']:.3f} "
            f"< {item['threshold']:.3f} (n = {item['n']})")
    return EvaluationResult(report, errors, snr, sigma_xy)


def ablation(results: dict[str, Any], sensitivity: dict[str, Any],
             pair: tuple[str, str] = ABLATION) -> dict[str, Any] | None:
    """The condition token's contribution: the two networks of ``pair`` (:func:`ablation_pair`) side by side.

    From the split's per-estimator ``results`` (overall and per SNR bin: RMSE, RMSE / CRLB and the ratio
    of the two networks' RMSEs) and, where the sensitivity subset ran them, the conditioned network with
    its exact and its zero prior beside the network without the token on the same spots (the paper's
    "uninformed" reading of the zero prior against the network that never had one). ``None`` when either
    network was not run.
    """
    with_token, without = pair
    if with_token not in results or without not in results:
        return None
    a, b = results[with_token], results[without]

    def side_by_side(x: dict, y: dict) -> dict[str, Any]:
        ratio = y["rmse_px"] / x["rmse_px"] if x["rmse_px"] else None
        return {"n": x["n"], "crlb_px": x["crlb_px"],
                with_token: {"rmse_px": x["rmse_px"], "rmse_over_crlb": x["rmse_over_crlb"]},
                without: {"rmse_px": y["rmse_px"], "rmse_over_crlb": y["rmse_over_crlb"]},
                "rmse_ratio_without_over_with": ratio}

    out: dict[str, Any] = {"estimators": list(pair), "overall": side_by_side(a, b),
                           "by_snr_bin": [side_by_side(x, y) | {"snr_db_lo": x["snr_db_lo"], "snr_db_hi": x["snr_db_hi"]}
                                          for x, y in zip(a["by_snr_bin"], b["by_snr_bin"])]}
    sens = sensitivity.get("estimators", {})
    if with_token in sens and without in sens:
        out["subset"] = {"n": sensitivity["n"],
                         f"{with_token} exact prior": sens[with_token]["exact"],
                         f"{with_token} zero prior": sens[with_token]["zero"],
                         without: sens[without]["exact"]}
    return out


def _fmt(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=str))


def _prior_sensitivity(ests: dict, data: dict, sigma_xy: np.ndarray, settings: EvaluationSettings,
                       perturb_priors: Callable, log: Callable[[str], None],
                       edges: tuple[float, ...] = metrics.SNR_EDGES_DB) -> dict[str, Any]:
    users = [name for name in ests if PRIORS in getattr(type(ests[name]), "needs", frozenset())]
    if not users:
        return {"estimators": {}, "n": 0, "note": "no estimator that uses priors was run"}
    n = data["windows"].shape[0]
    keep = _subset(n, settings.sensitivity_n, np.random.default_rng([settings.seed, 2]))
    rng = np.random.default_rng([settings.seed, 3])
    seidel = data["seidel"][keep]
    priors = {"exact": seidel}
    for g in GAMMAS:
        priors[f"gamma={g:g}"] = perturb_priors(seidel, g, rng)
    priors["zero"] = np.zeros_like(seidel)
    windows, truth, snr, sig = data["windows"][keep], data["truth_xy"][keep], data["snr_db"][keep], sigma_xy[keep]
    azimuth = None if data.get("azimuth_rad") is None else data["azimuth_rad"][keep]
    out: dict[str, Any] = {}
    for name in users:
        rows = {}
        for label, prior in priors.items():
            result = ests[name].estimate(windows, prior, azimuth_rad=azimuth)
            err = result.xy - truth
            row = _accuracy(err, sig, snr, result.sigma_xy, edges)
            row["flags"] = _flag_counts(result.flags)
            rows[label] = row
            log(f"prior sensitivity {name} {label}: RMSE {_fmt(row['rmse_px'], 4)} px")
        out[name] = rows
    return {"estimators": out, "n": int(keep.size), "seed": settings.seed,
            "perturbation": "S_i (1 + gamma eps), eps ~ N(0, 1) per spot and coefficient (paper eq. 8)",
            "bound": "at the true Seidel vector"}


def _conditions(ests: dict, ds_config: Any, model: Any, settings: EvaluationSettings, render: Callable,
                conditions: tuple, log: Callable[[str], None]) -> dict[str, Any]:
    if settings.conditions_n == 0 or not ests:
        return {"conditions": [], "n_per_condition": 0}
    t0 = time.perf_counter()
    seed = settings.conditions_seed
    samples = render(ds_config, settings.conditions_n, seed, conditions)
    log(f"conditions: {len(conditions)} x {settings.conditions_n} spots rendered in {time.perf_counter() - t0:.1f} s")
    rows = []
    for cond, data in zip(conditions, samples):
        sig = bound_at_truth(data, model)
        row = {"name": cond.name, "seidel_rad": list(cond.seidel_rad), "n": int(data["windows"].shape[0]),
               "crlb_px": float(np.sqrt(np.mean((sig ** 2).sum(axis=1)))), "estimators": {}}
        for name, est in ests.items():
            result = est.estimate(data["windows"], data["seidel"], azimuth_rad=data.get("azimuth_rad"))
            summary = metrics.error_summary(result.xy - data["truth_xy"], sig)
            summary["flags_any"] = int(np.count_nonzero(result.flags))
            row["estimators"][name] = summary
        rows.append(row)
    log(f"conditions: estimated in {time.perf_counter() - t0:.1f} s")
    return {"conditions": rows, "n_per_condition": settings.conditions_n, "seed": seed,
            "snr_db_range": list(ds_config.snr_db_range), "priors": "the condition's exact Seidel vector"}
