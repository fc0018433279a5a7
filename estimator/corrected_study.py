"""The model-corrected centroids (``atcog-mc``, ``windowed-mc``, ``gfit-mc``) against the bound: passes,
estimated signal and background, perturbed priors, speed, and where the correction fails.

Spots. Two regimes of fresh spots, rendered by the data-set generator (:func:`simulator.dataset.generate.
make_samples`: its own ``SpotModel`` with the data set's numerics, 96 pupil samples, independent of the
correction's 64) from ``DatasetConfig(seed=seed)`` with

- ``bench``: Seidel terms uniform in +-pi, peak SNR 30-42 dB, background 20 e-/px, read noise 5 e-
  (the wedge bench's noise, ``scenes/wedge-49px.toml``);
- ``dataset``: the synthetic data set's draw (+-4 pi, 5-30 dB, 2 e-/px, 3 e-).

The bound is :func:`estimator.bound.crlb` at the truth (true Seidel vector, signal, background, read noise)
with the generator's model; every ratio is ``sqrt(mean |e|^2) / sqrt(mean(sigma_x^2 + sigma_y^2))`` over
all spots of a regime, flagged or not (a flagged spot keeps the base position).

Runs per regime and base estimator (all with the true Seidel vector as prior unless perturbed):

1. ``passes``: RMSE / CRLB after 0 (the base estimator alone) to ``max_passes`` passes, for the
   fixed-point rule and the Broyden rule (``update``); signal and background estimated from the window.
2. ``known_signal``: two passes with the true signal and background instead of the window's estimates.
3. ``perturbed``: two passes with priors ``S_i (1 + gamma eps)`` (paper eq. 8, :func:`estimator.bound_eval.
   perturb_priors`), gamma = 0.05, 0.1, 0.2.
4. ``coverage``: the fraction of per-axis errors within the estimator's own ``sigma_xy`` (0.683 for
   calibrated Gaussian errors; :func:`estimator.evaluate.metrics.coverage_1sigma`) and the RMS of
   ``e / sigma`` per axis; the ``mle`` on the same spots as the reference.
5. ``by_strength``: RMSE / CRLB of the base and the two-pass correction by the largest ``|S_i|`` of the
   spot (thirds of the range).
6. ``diagnosis`` (where the correction fails, and why): on ``diag_spots`` spots of the regime, ``diag_draws``
   fresh noise draws of each spot's expected window; per spot the base estimator's mean over the draws
   minus its answer on the noiseless window (the *noise-induced bias*, which a correction computed on the
   noiseless window cannot see) and its standard deviation over the draws. Reported as RMS over spots,
   each over the spot's bound ``sigma_r``: ``RMSE_mc^2 ~ sd^2 + noise_bias^2``; ``sd / CRLB > 1`` is the
   base estimator's own inefficiency, which no bias correction removes.
7. ``speed``: spots per second of ``*-mc`` with per-spot priors (``tabulate="off"``) and of a sequence of
   ``sequence_frames`` windows of one prior (``tabulate="on"``: the first call builds the tables, the
   second reads them), each beside the base estimator alone on the same windows in the same process (the
   ratio is the figure that least depends on the machine's load, which is recorded before and after);
   the correction's own cost is ``1 / (t_mc - t_base)`` per spot. ``tabulated_vs_rendered``: the largest
   and RMS difference between the tabulated and the rendered correction of the sequence's spots.

Writes ``model-corrected.json``, ``.md`` and ``.png`` (default into ``docs/benchmarks``).
"""
from __future__ import annotations

import argparse
import logging
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["BASES", "REGIMES", "make_regime", "run_study", "markdown_report", "write_figure", "write_report",
           "main"]

BASES: tuple[str, ...] = ("atcog", "windowed", "gfit")
"""Base estimators; their corrected versions are ``<base>-mc``."""

REGIMES: dict[str, dict[str, Any]] = {
    "bench": {"seidel_range_rad": math.pi, "snr_db_range": (30.0, 42.0), "background_e": 20.0, "read_noise_e": 5.0},
    "dataset": {},
}
"""``DatasetConfig`` overrides of each regime (``dataset``: the synthetic data set's defaults)."""

GAMMAS: tuple[float, ...] = (0.05, 0.1, 0.2)
STEM = "model-corrected"

_LOG = logging.getLogger(__name__)


def make_regime(name: str, n: int, seed: int) -> tuple[Any, dict[str, np.ndarray]]:
    """``(config, data)``: ``n`` fresh spots of regime ``name`` and their per-axis bound ``sigma_xy``."""
    from estimator.bound import crlb
    from simulator.dataset import DatasetConfig
    from simulator.dataset.generate import make_samples, spot_model

    config = DatasetConfig(n=max(int(n), 3), seed=int(seed), **REGIMES[name])
    model = spot_model(config)
    data = make_samples(config, np.arange(n), model)
    bound = crlb(data["seidel"], data["truth_xy"], data["signal_e"], data["background_e"], data["read_noise_e"],
                 model=model, azimuth_rad=data.get("azimuth_rad"))
    data["sigma_xy"] = np.stack([bound.sigma_x, bound.sigma_y], axis=1)
    return config, data


def _ratio(err: np.ndarray, sigma_xy: np.ndarray) -> float:
    return float(np.sqrt(np.mean((err ** 2).sum(axis=1)) / np.mean((sigma_xy ** 2).sum(axis=1))))


def _coverage(err: np.ndarray, est_sigma: np.ndarray) -> dict[str, float]:
    from estimator.evaluate.metrics import coverage_1sigma

    z = err / est_sigma
    finite = np.isfinite(z)
    return {"coverage_1sigma": coverage_1sigma(err, est_sigma),
            "rms_z": float(np.sqrt(np.mean(z[finite] ** 2))) if finite.any() else None,
            "infinite_sigma": int(np.count_nonzero(~np.isfinite(est_sigma).all(axis=1)))}


def _build(base: str, config: Any, **options: Any) -> Any:
    import estimator

    cls = type(estimator.get(f"{base}-mc"))
    return cls.from_dataset_config(config.to_dict(), **options)


def _regime_runs(config: Any, data: dict, max_passes: int, rng: np.random.Generator,
                 log: Any) -> dict[str, Any]:
    from estimator.bound_eval import perturb_priors

    windows, truth, seidel, sig = data["windows"], data["truth_xy"], data["seidel"], data["sigma_xy"]
    az = data.get("azimuth_rad")
    strength = np.abs(seidel).max(axis=1)
    edges = np.quantile(strength, [0.0, 1 / 3, 2 / 3, 1.0])
    bins = np.clip(np.searchsorted(edges[1:-1], strength, side="right"), 0, 2)
    perturbed = {g: perturb_priors(seidel, g, rng) for g in GAMMAS}
    out: dict[str, Any] = {}
    for base in BASES:
        row: dict[str, Any] = {"passes": {}}
        for update in ("fixed-point", "broyden"):
            est = _build(base, config, passes=max_passes, tabulate="off", update=update)
            t0 = time.perf_counter()
            res = est.correct(windows, seidel, az)
            row["passes"][update] = [_ratio(x - truth, sig) for x in res.xy_by_pass]
            log(f"  {base}-mc {update}: RMSE/CRLB by pass {[round(v, 3) for v in row['passes'][update]]} "
                f"({time.perf_counter() - t0:.1f} s)")
        two = _build(base, config, passes=2, tabulate="off")
        res2 = two.correct(windows, seidel, az)
        known = two.correct(windows, seidel, az, signal_e=data["signal_e"], background=data["background_e"])
        row["raw"] = _ratio(res2.base_xy - truth, sig)
        row["two_passes"] = _ratio(res2.xy - truth, sig)
        clean = res2.flags == 0
        row["two_passes_unflagged"] = _ratio(res2.xy[clean] - truth[clean], sig[clean])
        row["n_flagged"] = int(np.count_nonzero(~clean))
        nc = _build(base, config, passes=2, tabulate="off", correct_flags=4).correct(windows, seidel, az)
        row["two_passes_not_converged_corrected"] = _ratio(nc.xy - truth, sig)
        row["known_signal"] = _ratio(known.xy - truth, sig)
        row["signal_estimate_rel_rms"] = float(np.sqrt(np.mean((res2.signal_e[res2.corrected] /
                                                                data["signal_e"][res2.corrected] - 1) ** 2)))
        row["perturbed"] = {}
        for g, prior in perturbed.items():
            r = two.correct(windows, prior, az)
            row["perturbed"][f"gamma={g:g}"] = _ratio(r.xy - truth, sig)
        row["coverage"] = _coverage(res2.xy - truth, res2.sigma_xy)
        row["flags"] = {"fallback": int(np.count_nonzero(res2.flags & 2)),
                        "not_converged": int(np.count_nonzero(res2.flags & 4)),
                        "any": int(np.count_nonzero(res2.flags))}
        row["by_strength"] = []
        for k in range(3):
            sel = bins == k
            row["by_strength"].append({"max_abs_seidel_rad": [float(edges[k]), float(edges[k + 1])],
                                       "n": int(sel.sum()), "raw": _ratio(res2.base_xy[sel] - truth[sel], sig[sel]),
                                       "corrected": _ratio(res2.xy[sel] - truth[sel], sig[sel])})
        out[base] = row
        log(f"  {base}-mc: raw {row['raw']:.2f}, two passes {row['two_passes']:.3f}, known S/B "
            f"{row['known_signal']:.3f}, perturbed {[round(v, 3) for v in row['perturbed'].values()]}, "
            f"coverage {row['coverage']['coverage_1sigma']:.3f}")
    return out


def _mle_reference(config: Any, data: dict) -> dict[str, Any]:
    from estimator.mle import MaximumLikelihood

    est = MaximumLikelihood.from_dataset_config(config.to_dict())
    t0 = time.perf_counter()
    res = est.estimate(data["windows"], data["seidel"], azimuth_rad=data.get("azimuth_rad"))
    err = res.xy - data["truth_xy"]
    return {"rmse_over_crlb": _ratio(err, data["sigma_xy"]), **_coverage(err, res.sigma_xy),
            "seconds_per_spot": (time.perf_counter() - t0) / data["windows"].shape[0]}


def _diagnosis(config: Any, data: dict, n_spots: int, n_draws: int, rng: np.random.Generator) -> dict[str, Any]:
    """Noise-induced bias and scatter of each base estimator, over the spots' bound (module notes)."""
    import estimator
    from simulator.dataset.generate import spot_model

    k = min(int(n_spots), data["windows"].shape[0])
    model = spot_model(config)
    unit = model(data["seidel"][:k], data["truth_xy"][:k], azimuth_rad=None if data.get("azimuth_rad") is None
                 else data["azimuth_rad"][:k])
    expected = data["signal_e"][:k, None, None] * unit + data["background_e"][:k, None, None]
    read = data["read_noise_e"][:k, None, None, None]
    draws = rng.poisson(np.repeat(expected[:, None], n_draws, axis=1)) + rng.normal(0.0, 1.0, (k, n_draws) +
                                                                                      expected.shape[1:]) * read
    sigma_r = np.hypot(data["sigma_xy"][:k, 0], data["sigma_xy"][:k, 1])
    out: dict[str, Any] = {"n_spots": k, "n_draws": int(n_draws)}
    for base in BASES:
        est = estimator.get(base)
        clean = est.estimate(expected).xy
        noisy = est.estimate(draws.reshape((-1,) + expected.shape[1:])).xy.reshape(k, n_draws, 2)
        mean = noisy.mean(axis=1)
        bias = np.hypot(*(mean - clean).T) / sigma_r
        sd = np.sqrt(noisy.var(axis=1).sum(axis=1)) / sigma_r
        out[base] = {"noise_bias_over_crlb_rms": float(np.sqrt(np.mean(bias ** 2))),
                     "noise_bias_over_crlb_max": float(bias.max()),
                     "sd_over_crlb_rms": float(np.sqrt(np.mean(sd ** 2)))}
    return out


def _timed(fn: Any, repeats: int = 2) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _speed(config: Any, data: dict, frames: int, rng: np.random.Generator) -> dict[str, Any]:
    import estimator
    from estimator.corrected import cache_info, clear_cache
    from simulator.dataset.generate import spot_model

    windows, seidel, az = data["windows"], data["seidel"], data.get("azimuth_rad")
    n = windows.shape[0]
    # A sequence: one spot's prior, its paraxial point within half a pixel of the window centre.
    model = spot_model(config)
    centre = (config.window - 1) / 2.0
    truth = centre + rng.uniform(-0.5, 0.5, (frames, 2))
    prior = np.repeat(seidel[:1], frames, axis=0)
    seq_az = None if az is None else np.repeat(az[:1], frames)
    expected = data["signal_e"][0] * model(prior, truth, azimuth_rad=seq_az) + data["background_e"][0]
    seq = rng.poisson(expected) + rng.normal(0.0, float(data["read_noise_e"][0]), expected.shape)
    out: dict[str, Any] = {"per_spot_n": int(n), "sequence_frames": int(frames)}
    for base in BASES:
        plain = estimator.get(base)
        plain.estimate(windows[:4])
        t_base = _timed(lambda: plain.estimate(windows))
        est = _build(base, config, tabulate="off")
        est.estimate(windows[:4], seidel[:4], azimuth_rad=None if az is None else az[:4])
        t_mc = _timed(lambda: est.estimate(windows, seidel, azimuth_rad=az), repeats=1)
        t_seq_base = _timed(lambda: plain.estimate(seq))
        tab = _build(base, config, tabulate="on")
        clear_cache()
        t0 = time.perf_counter()
        first = tab.estimate(seq, prior, azimuth_rad=seq_az)
        t_first = time.perf_counter() - t0
        info = cache_info()
        t_warm = _timed(lambda: tab.estimate(seq, prior, azimuth_rad=seq_az))
        direct = _build(base, config, tabulate="off").estimate(seq[:200], prior[:200],
                                                               azimuth_rad=None if seq_az is None else seq_az[:200])
        diff = first.xy[:200] - direct.xy
        out[base] = {
            "base_spots_per_s": n / t_base,
            "per_spot_spots_per_s": n / t_mc,
            "per_spot_over_base": t_base / t_mc,
            "sequence_base_spots_per_s": frames / t_seq_base,
            "tabulated_first_call_spots_per_s": frames / t_first,
            "tabulated_spots_per_s": frames / t_warm,
            "tabulated_correction_only_spots_per_s": frames / (t_warm - t_seq_base) if t_warm > t_seq_base else None,
            "tables_built": info["misses"], "table_renders": info["renders"],
            "tabulated_vs_rendered_max_px": float(np.abs(diff).max()),
            "tabulated_vs_rendered_rms_px": float(np.sqrt(np.mean(diff ** 2))),
        }
    clear_cache()
    return out


def run_study(n: int = 200, seed: int = 20_240_614, max_passes: int = 4, diag_spots: int = 40, diag_draws: int = 50,
              sequence_frames: int = 2000, regimes: Sequence[str] = ("bench", "dataset"), mle: bool = True,
              log: Any = None) -> dict[str, Any]:
    """The whole study (module notes); JSON-serialisable.  ``log`` takes each progress line (default: this
    module's logger, at INFO)."""
    log = _LOG.info if log is None else log
    import drjit

    from simulator.machine import machine_info

    result: dict[str, Any] = {
        "format": "doublespot-model-corrected/1", "n_per_regime": int(n), "seed": int(seed),
        "max_passes": int(max_passes), "regime_settings": {k: dict(v) for k, v in REGIMES.items() if k in regimes},
        "machine_before": machine_info(drjit_threads=drjit.thread_count(),
                                       omp_num_threads=os.environ.get("OMP_NUM_THREADS")),
        "regimes": {},
    }
    t_start = time.perf_counter()
    for k, name in enumerate(regimes):
        rng = np.random.default_rng([seed, k])
        t0 = time.perf_counter()
        config, data = make_regime(name, n, seed + k)
        log(f"{name}: {n} spots and their bound in {time.perf_counter() - t0:.1f} s")
        entry: dict[str, Any] = {"crlb_px": float(np.sqrt(np.mean((data["sigma_xy"] ** 2).sum(axis=1)))),
                                 "estimators": _regime_runs(config, data, max_passes, rng, log)}
        if mle:
            entry["mle"] = _mle_reference(config, data)
            log(f"  mle: RMSE/CRLB {entry['mle']['rmse_over_crlb']:.3f}, "
                f"coverage {entry['mle']['coverage_1sigma']:.3f}")
        entry["diagnosis"] = _diagnosis(config, data, diag_spots, diag_draws, rng)
        entry["speed"] = _speed(config, data, sequence_frames, rng)
        log("  speed: " + ", ".join(f"{b}-mc {v['per_spot_spots_per_s']:.0f}/s per spot, "
                                     f"{v['tabulated_spots_per_s']:.0f}/s tabulated"
                                     for b, v in entry["speed"].items() if isinstance(v, dict)))
        result["regimes"][name] = entry
    result["machine_after"] = machine_info()
    result["wall_seconds"] = time.perf_counter() - t_start
    return result


def _f(value: Any, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def markdown_report(result: dict[str, Any], command: str = "") -> str:
    """The study as a Markdown page."""
    mb, ma = result["machine_before"], result["machine_after"]
    lines = [
        "# Model-corrected centroids against the bound",
        "",
        f"Regenerate with `{command or 'python scripts/bench_model_corrected.py'}` (logic in "
        "`estimator/corrected_study.py`; `docs/estimators.md` describes the estimators).",
        "",
        f"{result['n_per_regime']} fresh spots per regime (seed {result['seed']}), rendered by the data-set "
        "generator with its own model (96 pupil samples); the correction's model has 64. Priors are the true "
        "Seidel vectors unless perturbed; signal and background are estimated from each window unless known. "
        "RMSE / CRLB over all spots of a regime, flagged or not.",
        "",
        f"Machine: {mb['cpu']}, {mb['logical_cores']} logical cores ({mb['usable_cores']} usable), Dr.Jit threads "
        f"{mb.get('drjit_threads')}, load average {mb['load_average_1_5_15']} (1, 5, 15 min) before and "
        f"{ma['load_average_1_5_15']} after; {result['wall_seconds']:.0f} s in all.",
    ]
    lines += ["", "## Targets", "", "| target | measured | met |", "|---|---|---|"]
    for text, value, ok in _targets(result):
        lines.append(f"| {text} | {value} | {'yes' if ok else 'no'} |")
    for name, reg in result["regimes"].items():
        s = result["regime_settings"][name]
        desc = ", ".join(f"{k} {v}" for k, v in s.items()) or "the synthetic data set's defaults"
        lines += ["", f"## Regime `{name}` ({desc}); CRLB {reg['crlb_px']:.4f} px", "",
                  "| estimator | raw | 2 passes | unflagged only | NOT_CONVERGED corrected | known S, B | gamma 0.05 "
                  "| gamma 0.1 | gamma 0.2 | coverage 1 sigma | rms z | flagged (FALLBACK, NOT_CONVERGED) |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for base, row in reg["estimators"].items():
            p, c, fl = row["perturbed"], row["coverage"], row["flags"]
            lines.append(f"| `{base}-mc` | {row['raw']:.2f} | {row['two_passes']:.3f} | "
                         f"{row['two_passes_unflagged']:.3f} | {row['two_passes_not_converged_corrected']:.3f} | "
                         f"{row['known_signal']:.3f} | {p['gamma=0.05']:.3f} | {p['gamma=0.1']:.3f} | "
                         f"{p['gamma=0.2']:.3f} | {_f(c['coverage_1sigma'])} | {_f(c['rms_z'], 2)} | "
                         f"{fl['any']} ({fl['fallback']}, {fl['not_converged']}) |")
        if "mle" in reg:
            m = reg["mle"]
            lines.append(f"| `mle` (reference) | {m['rmse_over_crlb']:.3f} | | | | | | | | "
                         f"{_f(m['coverage_1sigma'])} | "
                         f"{_f(m['rms_z'], 2)} | |")
        lines += ["", "RMSE / CRLB against the number of passes (0: the base estimator):", "",
                  "| estimator | rule | " + " | ".join(str(k) for k in range(result["max_passes"] + 1)) + " |",
                  "|---|---|" + "---|" * (result["max_passes"] + 1)]
        for base, row in reg["estimators"].items():
            for rule, vals in row["passes"].items():
                lines.append(f"| `{base}-mc` | {rule} | " + " | ".join(f"{v:.3f}" for v in vals) + " |")
        lines += ["", "By aberration strength (largest |S_i| of the spot, thirds of the draws): RMSE / CRLB raw -> "
                  "corrected.", "", "| estimator | " + " | ".join(
                      f"{b['max_abs_seidel_rad'][0]:.1f}-{b['max_abs_seidel_rad'][1]:.1f} rad"
                      for b in next(iter(reg["estimators"].values()))["by_strength"]) + " |", "|---|---|---|---|"]
        for base, row in reg["estimators"].items():
            lines.append(f"| `{base}-mc` | " + " | ".join(f"{b['raw']:.2f} -> {b['corrected']:.3f}"
                                                          for b in row["by_strength"]) + " |")
        d = reg["diagnosis"]
        lines += ["", f"Diagnosis on {d['n_spots']} spots x {d['n_draws']} noise draws: per spot, the base "
                  "estimator's mean over the draws minus its noiseless answer (noise-induced bias) and its scatter, "
                  "both over the spot's sigma_r, RMS over the spots.", "",
                  "| base | noise-induced bias / CRLB (rms) | (max) | scatter / CRLB (rms) |", "|---|---|---|---|"]
        for base in BASES:
            v = d[base]
            lines.append(f"| `{base}` | {v['noise_bias_over_crlb_rms']:.3f} | {v['noise_bias_over_crlb_max']:.3f} | "
                         f"{v['sd_over_crlb_rms']:.3f} |")
        sp = reg["speed"]
        lines += ["", f"Speed ({sp['per_spot_n']} spots with per-spot priors; a sequence of {sp['sequence_frames']} "
                  "frames of one prior, tabulated), spots per second, with the base estimator alone on the same "
                  "windows in the same process:", "",
                  "| estimator | base | per-spot priors | ratio to base | sequence: base | tabulated, first call | "
                  "tabulated | correction alone | tables (renders) | tabulated - rendered max / rms px |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for base in BASES:
            v = sp[base]
            lines.append(f"| `{base}-mc` | {v['base_spots_per_s']:,.0f} | {v['per_spot_spots_per_s']:,.0f} | "
                         f"{v['per_spot_over_base']:.3f} | {v['sequence_base_spots_per_s']:,.0f} | "
                         f"{v['tabulated_first_call_spots_per_s']:,.0f} | {v['tabulated_spots_per_s']:,.0f} | "
                         f"{_f(v['tabulated_correction_only_spots_per_s'], 0)} | {v['tables_built']} "
                         f"({v['table_renders']}) | {v['tabulated_vs_rendered_max_px']:.1e} / "
                         f"{v['tabulated_vs_rendered_rms_px']:.1e} |")
    return "\n".join(lines) + "\n"


def _targets(result: dict[str, Any]) -> list[tuple[str, str, bool]]:
    """The issue's targets against this run: ``(target, measured, met)``."""
    out = []
    regs = result["regimes"]
    if "bench" in regs:
        for base in BASES:
            v = regs["bench"]["estimators"][base]["two_passes"]
            out.append((f"bench: `{base}-mc` RMSE / CRLB <= 1.3", f"{v:.3f}", v <= 1.3))
    if "dataset" in regs:
        v = regs["dataset"]["estimators"]["gfit"]["two_passes"]
        out.append(("data-set draw: `gfit-mc` RMSE / CRLB <= 1.5 overall", f"{v:.3f}", v <= 1.5))
    for name, reg in regs.items():
        sp = reg["speed"]
        tab = [sp[b]["tabulated_correction_only_spots_per_s"] for b in BASES]
        per = [sp[b]["per_spot_spots_per_s"] for b in BASES]
        worst_tab = min((t for t in tab if t is not None), default=None)
        out.append((f"{name}: tabulated correction >= 10,000 spots/s (slowest of the three, correction alone)",
                    "-" if worst_tab is None else f"{worst_tab:,.0f}", worst_tab is not None and worst_tab >= 1e4))
        out.append((f"{name}: per-spot priors >= 700 spots/s (slowest of the three, base included)",
                    f"{min(per):,.0f}", min(per) >= 700))
    return out


def write_figure(result: dict[str, Any], path: str | os.PathLike) -> Path:
    """RMSE / CRLB against passes (both rules) and against the prior perturbation, one row per regime
    (written atomically)."""
    import matplotlib

    from simulator.io.atomic import save_figure

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    regimes = list(result["regimes"])
    fig, axes = plt.subplots(len(regimes), 2, figsize=(11, 4 * len(regimes)), squeeze=False)
    colours = {"atcog": "C0", "windowed": "C1", "gfit": "C2"}
    for r, name in enumerate(regimes):
        reg = result["regimes"][name]
        ax = axes[r, 0]
        for base, row in reg["estimators"].items():
            for rule, style in (("fixed-point", "--"), ("broyden", "-")):
                vals = row["passes"][rule]
                ax.plot(range(len(vals)), vals, style, marker="o", color=colours[base], label=f"{base}-mc {rule}")
        if "mle" in reg:
            ax.axhline(reg["mle"]["rmse_over_crlb"], color="k", lw=0.8, ls=":", label="mle")
        ax.axhline(1.0, color="grey", lw=0.8)
        ax.set_yscale("log")
        ax.set_xlabel("passes")
        ax.set_ylabel("RMSE / CRLB")
        ax.set_title(f"{name}: accuracy against passes")
        ax.legend(fontsize=7)
        ax = axes[r, 1]
        gam = [0.0, *GAMMAS]
        for base, row in reg["estimators"].items():
            vals = [row["two_passes"], *(row["perturbed"][f"gamma={g:g}"] for g in GAMMAS)]
            ax.plot(gam, vals, marker="o", color=colours[base], label=f"{base}-mc (2 passes)")
        ax.axhline(1.0, color="grey", lw=0.8)
        ax.set_yscale("log")
        ax.set_xlabel("prior perturbation gamma (S_i (1 + gamma eps))")
        ax.set_ylabel("RMSE / CRLB")
        ax.set_title(f"{name}: accuracy against the prior's error")
        ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def write_report(result: dict[str, Any], out_dir: str | os.PathLike, command: str = "") -> tuple[Path, Path, Path]:
    """Write ``model-corrected.{json,md,png}`` into ``out_dir`` (atomically); return their paths."""
    from simulator.io.atomic import write_json_and_markdown

    result = dict(result, command=command)
    js, md = write_json_and_markdown(out_dir, STEM, result, markdown_report(result, command))
    png = write_figure(result, Path(out_dir) / f"{STEM}.png")
    return js, md, png


def main(argv: list[str] | None = None) -> int:
    """Command line of ``scripts/bench_model_corrected.py``."""
    import shlex
    import sys

    parser = argparse.ArgumentParser(description="Model-corrected centroids against the bound")
    parser.add_argument("--n", type=int, default=600, help="fresh spots per regime (default 600; small run: 200)")
    parser.add_argument("--seed", type=int, default=20_240_614, help="seed of the spots and perturbations")
    parser.add_argument("--max-passes", type=int, default=4, help="passes of the accuracy-against-passes run")
    parser.add_argument("--diag-spots", type=int, default=40, help="spots of the noise diagnosis (default 40)")
    parser.add_argument("--diag-draws", type=int, default=50, help="noise draws per spot there (default 50)")
    parser.add_argument("--frames", type=int, default=2000, help="frames of the tabulated sequence (default 2000)")
    parser.add_argument("--regimes", nargs="+", default=["bench", "dataset"], choices=sorted(REGIMES))
    parser.add_argument("--no-mle", action="store_true", help="skip the mle reference rows")
    parser.add_argument("--out", default="docs/benchmarks", help="output folder (default docs/benchmarks)")
    args = parser.parse_args(argv)
    command = shlex.join(["python", "scripts/bench_model_corrected.py", *(sys.argv[1:] if argv is None else argv)])
    result = run_study(args.n, args.seed, args.max_passes, args.diag_spots, args.diag_draws, args.frames,
                       tuple(args.regimes), not args.no_mle, log=print)
    paths = write_report(result, args.out, command)
    print(markdown_report(result, command))
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0
