"""Classic estimators: time per spot on noisy Gaussian windows, and the GFit fallback rate versus photons.

The spots are pixel-integrated (erf) 2-D Gaussians of total flux ``N`` photo-electrons at a random
sub-pixel position near the window centre, on a uniform background, with Poisson shot noise and
Gaussian read noise from :class:`simulator.detector.DetectorNoise` (gain 1), stored as float32 as in the
data set (every count below 2**24 is exact; the read noise is far above float32 rounding). Every draw
comes from ``numpy.random.SeedSequence(seed)``: child 0 makes the timing set, child ``1 + k`` the k-th
fallback row.

Timing: each estimator's :meth:`~estimator.base.Estimator.estimate` on the whole batch (input checks and
the float64 conversion included), after a warm-up call on 64 windows; process CPU time
(:func:`time.process_time`, all threads of this process) and wall time, median of ``repeats`` calls,
divided by the batch size. The classic estimators are plain numpy, so CPU time per spot is the figure that
least depends on other work on the machine; the BLAS thread count (``OPENBLAS_NUM_THREADS``, set to 1 by
``scripts/bench_classic.py``) is recorded.

Fallback: :class:`~estimator.gfit.GaussianFit` on ``n`` spots per photon count; the counts of
``FALLBACK`` and ``NOT_CONVERGED`` flags, their rates, and the total SNR
``N / sqrt(N + H W (b + r^2))`` (:func:`simulator.detector.total_snr_db_of` over the whole window) and the
median peak SNR of the project's convention (:func:`simulator.detector.snr_db_of`), both ``20 log10``.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.special import erf

from benchmarks.harness import machine_record, time_calls
from benchmarks.harness import write_report as _write_report
from estimator.base import Estimator, Flag
from estimator.classic import AdaptiveThresholdCoG, CenterOfGravity, IntensityWeightedCoG, ThresholdedCoG
from estimator.gfit import GaussianFit
from estimator.windowed import WindowedCentroid

__all__ = [
    "ESTIMATORS",
    "SpotSet",
    "gaussian_windows",
    "noisy_spots",
    "fallback_spots",
    "time_estimators",
    "gfit_fallback_rates",
    "machine_info",
    "run_benchmark",
    "markdown_report",
    "write_report",
    "main",
]

#: Benchmark label -> estimator factory, in the order of the report.
ESTIMATORS: dict[str, Callable[[], Estimator]] = {
    "cog": CenterOfGravity,
    "tcog": ThresholdedCoG,
    "atcog": AdaptiveThresholdCoG,
    "iwcog": IntensityWeightedCoG,
    "windowed": WindowedCentroid,
    "gfit (elliptical)": lambda: GaussianFit(shape="elliptical"),
}


def gaussian_windows(x0: np.ndarray, y0: np.ndarray, sigma_px: np.ndarray | float, size: int,
                     flux_e: np.ndarray | float, background_e: float = 0.0) -> np.ndarray:
    """``(B, size, size)`` float64 expected images of pixel-integrated 2-D Gaussians.

    Parameters
    ----------
    x0, y0 : numpy.ndarray
        ``(B,)`` spot centres in window pixels (x = column, y = row, pixel centres at integers); pixel
        ``j`` covers ``[j - 1/2, j + 1/2]``.
    sigma_px : float or numpy.ndarray
        Gaussian sigma in px, one value or ``(B,)``; > 0.
    size : int
        Window side in px (>= 3).
    flux_e : float or numpy.ndarray
        Total flux of each spot on the infinite plane, e-; the window holds the part that falls inside it.
    background_e : float
        Expected background per pixel, e-.
    """
    x0, y0 = np.atleast_1d(np.asarray(x0, np.float64)), np.atleast_1d(np.asarray(y0, np.float64))
    sigma = np.broadcast_to(np.asarray(sigma_px, np.float64), x0.shape)
    flux = np.broadcast_to(np.asarray(flux_e, np.float64), x0.shape)
    if int(size) != size or size < 3:
        raise ValueError(f"size: {size!r} must be an integer >= 3")
    if not np.all(sigma > 0):
        raise ValueError(f"sigma_px: {sigma.min()!r} must be > 0")
    edges = np.arange(size + 1, dtype=np.float64) - 0.5
    scale = np.sqrt(2.0) * sigma[:, None]
    ex = np.diff(0.5 * erf((edges[None] - x0[:, None]) / scale), axis=1)
    ey = np.diff(0.5 * erf((edges[None] - y0[:, None]) / scale), axis=1)
    return flux[:, None, None] * ey[:, :, None] * ex[:, None, :] + background_e


@dataclasses.dataclass(frozen=True)
class SpotSet:
    """A batch of noisy spot windows and their truth.

    Attributes
    ----------
    windows : numpy.ndarray
        ``(B, H, W)`` float32 noisy photo-electrons, ``[spot, row, col]``.
    truth_xy : numpy.ndarray
        ``(B, 2)`` float64 true centres ``(x, y)`` in window px.
    sigma_px, flux_e : numpy.ndarray
        ``(B,)`` Gaussian sigma (px) and total flux (e-) of each spot.
    """

    windows: np.ndarray
    truth_xy: np.ndarray
    sigma_px: np.ndarray
    flux_e: np.ndarray


def noisy_spots(n: int, rng: np.random.Generator, *, size: int = 32, sigma_px: tuple[float, float] = (1.6, 1.6),
                flux_e: tuple[float, float] = (1e3, 1e3), background_e: float = 10.0, read_noise_e: float = 3.0,
                offset_px: float = 1.0) -> SpotSet:
    """``n`` noisy Gaussian spots with sigma uniform and flux log-uniform in the given ranges.

    Centres are uniform within ``offset_px`` of the window centre ``(size - 1) / 2`` on each axis. The
    draws from ``rng`` are, in order: centres, sigmas, fluxes, then shot and read noise.
    """
    from simulator.detector import DetectorNoise, ReadNoise, ShotNoise

    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng: {rng!r} must be a numpy.random.Generator")
    if int(n) != n or n < 1:
        raise ValueError(f"n: {n!r} must be an integer >= 1")
    lo_f, hi_f = flux_e
    if not (0 < lo_f <= hi_f):
        raise ValueError(f"flux_e: {flux_e!r} must satisfy 0 < low <= high")
    if not (0 < sigma_px[0] <= sigma_px[1]):
        raise ValueError(f"sigma_px: {sigma_px!r} must satisfy 0 < low <= high")
    centre = (size - 1) / 2.0
    xy = centre + rng.uniform(-offset_px, offset_px, (n, 2))
    sigma = rng.uniform(*sigma_px, n)
    flux = np.exp(rng.uniform(np.log(lo_f), np.log(hi_f), n))
    expected = gaussian_windows(xy[:, 0], xy[:, 1], sigma, size, flux, background_e)
    noise = DetectorNoise(shot=ShotNoise(), read=ReadNoise(read_noise_e))
    return SpotSet(noise(expected, rng, dtype=np.float32), xy, sigma, flux)


def time_estimators(spots: SpotSet, repeats: int = 3,
                    estimators: dict[str, Callable[[], Estimator]] | None = None) -> list[dict[str, Any]]:
    """CPU and wall time per spot (median of ``repeats`` whole-batch calls), RMSE and flag counts."""
    if int(repeats) != repeats or repeats < 1:
        raise ValueError(f"repeats: {repeats!r} must be an integer >= 1")
    n = spots.windows.shape[0]
    rows = []
    for label, factory in (estimators or ESTIMATORS).items():
        est = factory()
        est.estimate(spots.windows[:64])
        timed = time_calls(lambda: est.estimate(spots.windows), repeats)
        result, cpu, wall = timed.result, timed.cpu_s, timed.wall_s
        err = result.xy - spots.truth_xy
        rows.append({
            "estimator": label, "spots": n, "repeats": int(repeats), "cpu_s": cpu, "wall_s": wall,
            "cpu_us_per_spot": float(np.median(cpu)) / n * 1e6,
            "wall_us_per_spot": float(np.median(wall)) / n * 1e6,
            "rmse_px": float(np.sqrt(np.mean(np.sum(err**2, axis=1)))),
            "fallback": result.count(Flag.FALLBACK), "no_signal": result.count(Flag.NO_SIGNAL),
        })
    return rows


def fallback_spots(flux_e: float, n: int, rng: np.random.Generator, *, sigma_px: float = 1.6,
                   background_e: float = 10.0, read_noise_e: float = 3.0, size: int = 32) -> SpotSet:
    """The spots of one fallback row: ``n`` spots of ``flux_e`` e-, centres within 0.5 px of the window centre."""
    return noisy_spots(n, rng, size=size, sigma_px=(sigma_px, sigma_px), flux_e=(flux_e, flux_e),
                       background_e=background_e, read_noise_e=read_noise_e, offset_px=0.5)


def gfit_fallback_rates(photons: Sequence[float], n: int, rngs: Sequence[np.random.Generator], *,
                        sigma_px: float = 1.6, background_e: float = 10.0, read_noise_e: float = 3.0,
                        size: int = 32) -> list[dict[str, Any]]:
    """GFit fallback and not-converged counts and rates on ``n`` spots per photon count (one rng each).

    Each row's spots are :func:`fallback_spots` drawn from its own generator; the row also holds the total
    and median peak SNR (dB) and the RMSE (px) of the spots that neither fell back nor had no signal.
    """
    from simulator.detector import snr_db_of, total_snr_db_of

    if len(rngs) != len(photons):
        raise ValueError(f"rngs: {len(rngs)} generators given for {len(photons)} photon counts")
    fit = GaussianFit(shape="elliptical")
    rows = []
    for flux, rng in zip(photons, rngs):
        spots = fallback_spots(flux, n, rng, sigma_px=sigma_px, background_e=background_e,
                               read_noise_e=read_noise_e, size=size)
        result = fit.estimate(spots.windows)
        unit = gaussian_windows(spots.truth_xy[:, 0], spots.truth_xy[:, 1], sigma_px, size, 1.0)
        peak_fraction = unit.max(axis=(1, 2))
        fallback = result.count(Flag.FALLBACK)
        not_converged = result.count(Flag.NOT_CONVERGED)
        ok = (result.flags & int(Flag.FALLBACK | Flag.NO_SIGNAL)) == 0
        err = result.xy[ok] - spots.truth_xy[ok]
        rows.append({
            "photons": float(flux), "spots": int(n),
            "total_snr_db": float(total_snr_db_of(flux, size * size, background_e, read_noise_e)),
            "peak_snr_db_median": float(np.median(snr_db_of(flux, peak_fraction, background_e, read_noise_e))),
            "fallback": fallback, "fallback_rate": fallback / n,
            "not_converged": not_converged, "not_converged_rate": not_converged / n,
            "rmse_px_fitted": float(np.sqrt(np.mean(np.sum(err**2, axis=1)))) if ok.any() else None,
        })
    return rows


def machine_info() -> dict[str, Any]:
    """:func:`benchmarks.harness.machine_record` with scipy (the BLAS thread settings are in every record)."""
    return machine_record(libraries=("scipy",))


def run_benchmark(timing_spots: int = 2000, fallback_spots: int = 1000,
                  photons: Sequence[float] = (100, 300, 1000, 10000, 100000), repeats: int = 3,
                  seed: int = 0) -> dict[str, Any]:
    """Timing on ``timing_spots`` mixed spots and GFit fallback rows; JSON-serialisable result.

    The timing set: 32 x 32 windows, sigma uniform in 1.2-2.5 px, flux log-uniform in 300-30,000 e-,
    background 10 e-/px, read noise 3 e-. Fallback rows: sigma 1.6 px, same background and read noise,
    ``fallback_spots`` per photon count.
    """
    children = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(1 + len(photons))]
    timing = {"spots": int(timing_spots), "size_px": 32, "sigma_px": [1.2, 2.5], "flux_e": [300.0, 30000.0],
              "background_e": 10.0, "read_noise_e": 3.0}
    fallback = {"spots_per_row": int(fallback_spots), "size_px": 32, "sigma_px": 1.6, "background_e": 10.0,
                "read_noise_e": 3.0}
    result: dict[str, Any] = {"seed": seed, "timing_set": timing, "fallback_set": fallback,
                              "machine_before": machine_info()}
    spots = noisy_spots(timing_spots, children[0], size=32, sigma_px=(1.2, 2.5), flux_e=(300.0, 30000.0),
                        background_e=10.0, read_noise_e=3.0)
    result["timing"] = time_estimators(spots, repeats)
    result["fallback"] = gfit_fallback_rates(photons, fallback_spots, children[1:], sigma_px=1.6,
                                             background_e=10.0, read_noise_e=3.0)
    result["machine_after"] = machine_info()
    return result


def markdown_report(result: dict[str, Any]) -> str:
    """The benchmark result as a Markdown page."""
    t, f, m = result["timing_set"], result["fallback_set"], result["machine_before"]
    lines = [
        "# Classic estimators: time per spot and GFit fallbacks",
        "",
        "Regenerate with `python scripts/bench_classic.py` (logic in `benchmarks/classic.py`).",
        "",
        f"Machine: {m['cpu']}, {m['logical_cores']} logical cores ({m['usable_cores']} usable), "
        f"OPENBLAS_NUM_THREADS={m['openblas_num_threads']}, numpy {m['numpy']}, scipy {m['scipy']}; load average "
        f"{m['load_average_1_5_15']} (1, 5, 15 min) before, {result['machine_after']['load_average_1_5_15']} "
        "after. CPU time is process time (all threads); wall time on a loaded machine is an upper bound of "
        "the idle one.",
        "",
        f"## Time per spot (seed {result['seed']})",
        "",
        f"Batch of {t['spots']} windows of {t['size_px']} x {t['size_px']} (float32 in), noisy pixel-integrated "
        f"Gaussians: sigma {t['sigma_px'][0]:g}-{t['sigma_px'][1]:g} px, {t['flux_e'][0]:,.0f}-"
        f"{t['flux_e'][1]:,.0f} e- (log-uniform), background {t['background_e']:g} e-/px, read noise "
        f"{t['read_noise_e']:g} e-; median of {result['timing'][0]['repeats']} whole-batch calls.",
        "",
        "| estimator | CPU time per spot (us) | wall time per spot (us) | RMSE (px) | fallbacks |",
        "| --- | --- | --- | --- | --- |",
    ]
    for row in result["timing"]:
        lines.append(f"| `{row['estimator']}` | {row['cpu_us_per_spot']:.1f} | {row['wall_us_per_spot']:.1f} | "
                     f"{row['rmse_px']:.3f} | {row['fallback']} |")
    lines += [
        "",
        "## GFit fallback rate versus photons",
        "",
        f"{f['spots_per_row']} spots per row, sigma {f['sigma_px']:g} px, background {f['background_e']:g} e-/px, "
        f"read noise {f['read_noise_e']:g} e-; total SNR = `N / sqrt(N + {f['size_px'] ** 2} (b + r^2))` over the "
        "window, peak SNR as in `docs/noise.md` (median over the row's sub-pixel positions), both in "
        "`20 log10`. RMSE over the spots that did not fall back.",
        "",
        "| photons | total SNR (dB) | peak SNR (dB) | fallback | not converged | RMSE of the fits (px) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for row in result["fallback"]:
        rmse = "-" if row["rmse_px_fitted"] is None else f"{row['rmse_px_fitted']:.3f}"
        lines.append(f"| {row['photons']:,.0f} | {row['total_snr_db']:.1f} | {row['peak_snr_db_median']:.1f} | "
                     f"{row['fallback']} ({100 * row['fallback_rate']:.1f} %) | "
                     f"{row['not_converged']} ({100 * row['not_converged_rate']:.1f} %) | {rmse} |")
    return "\n".join(lines) + "\n"


def write_report(result: dict[str, Any], out_dir: str | os.PathLike,
                 stem: str = "classic-estimators") -> tuple[Path, Path]:
    """Write ``STEM.json`` and ``STEM.md`` into ``out_dir`` atomically; return their paths."""
    js, md = _write_report(out_dir, stem, result, markdown_report(result))
    return js, md


def main(argv: list[str] | None = None) -> int:
    """Command line of ``scripts/bench_classic.py``."""
    parser = argparse.ArgumentParser(description="Classic estimators: time per spot and GFit fallback rate")
    parser.add_argument("--timing-spots", type=int, default=2000, help="batch size for timing (default 2000)")
    parser.add_argument("--fallback-spots", type=int, default=1000, help="spots per fallback row (default 1000)")
    parser.add_argument("--photons", type=float, nargs="+", default=[100, 300, 1000, 10000, 100000])
    parser.add_argument("--repeats", type=int, default=3, help="timed calls per estimator (default 3)")
    parser.add_argument("--seed", type=int, default=0, help="seed of every spot (default 0)")
    parser.add_argument("--out", default="docs/benchmarks", help="output folder (default docs/benchmarks)")
    args = parser.parse_args(argv)
    result = run_benchmark(args.timing_spots, args.fallback_spots, args.photons, args.repeats, args.seed)
    js, md = write_report(result, args.out)
    print(markdown_report(result))
    print(f"wrote {js} and {md}")
    return 0
