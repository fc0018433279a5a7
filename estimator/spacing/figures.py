"""Figures of the spacing report (matplotlib, Agg backend, imported on call).

- :func:`simulated_figure` (paper Figure 4): spacing trace per estimator against the truth, boxplot of
  the spacing errors, their histogram and the CDF of the absolute error.
- :func:`bench_figure` (paper Figure 7): per sequence the temporal trace of the measured spacing minus
  its mean and a boxplot of the same, per estimator.
- :func:`snr_figure`: spacing RMSE against SNR per estimator with the CRLB of the spacing.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from estimator.spacing.sequence import SequenceResult
from simulator.io.atomic import save_figure

__all__ = ["bench_figure", "simulated_figure", "snr_figure", "write_all"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _order(result: SequenceResult) -> list[str]:
    return sorted(result.runs, key=lambda n: result.runs[n].stats.rmse_px, reverse=True)


def simulated_figure(result: SequenceResult, path: str | Path) -> Path:
    """Four panels of one simulated sequence (trace, boxplot, histogram, CDF); writes ``path``."""
    plt = _plt()
    names = _order(result)
    fig, ax = plt.subplots(2, 2, figsize=(12, 8.5))
    frames = np.arange(result.truth.shape[0])
    for n in names:
        ax[0, 0].plot(frames, result.runs[n].along, lw=0.8, label=n)
    ax[0, 0].plot(frames, result.true_along, "k--", lw=1.2, label="truth")
    ax[0, 0].set(xlabel="frame", ylabel="spacing (px)", title=f"{result.name}: spacing per frame")
    ax[0, 0].legend(fontsize=7, ncol=2)
    errors = [result.runs[n].along - result.true_along for n in names]
    ax[0, 1].boxplot(errors, showfliers=True)
    ax[0, 1].set_xticks(range(1, len(names) + 1), names, rotation=30, fontsize=8)
    ax[0, 1].axhline(0.0, color="k", lw=0.6)
    ax[0, 1].set(ylabel="spacing error (px)", title="spacing error")
    span = max(float(np.max(np.abs(e))) for e in errors) if errors else 1.0
    bins = np.linspace(-span, span, 60)
    for n, e in zip(names, errors):
        ax[1, 0].hist(e, bins=bins, histtype="step", label=n)
    ax[1, 0].set(xlabel="spacing error (px)", ylabel="frames", title="error histogram")
    ax[1, 0].legend(fontsize=7)
    for n, e in zip(names, errors):
        a = np.sort(np.abs(e))
        ax[1, 1].plot(a, np.arange(1, a.size + 1) / a.size, label=n)
    if result.bound_px:
        ax[1, 1].axvline(result.bound_px, color="k", ls=":", label=f"CRLB {result.bound_px:.4f} px")
    ax[1, 1].set(xscale="log", xlabel="|spacing error| (px)", ylabel="fraction of frames", title="CDF")
    ax[1, 1].legend(fontsize=7)
    fig.suptitle(f"Simulated double-spot test, priors {result.priors}")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return Path(path)


def bench_figure(results: list[SequenceResult], path: str | Path) -> Path:
    """Trace and boxplot of the spacing minus its mean, one row per bench sequence; writes ``path``."""
    plt = _plt()
    fig, ax = plt.subplots(len(results), 2, figsize=(13, 4.2 * len(results)), squeeze=False)
    for row, result in enumerate(results):
        names = _order(result)
        frames = np.arange(result.truth.shape[0])
        for n in names:
            run = result.runs[n]
            ax[row, 0].plot(frames, run.along - run.along.mean(), lw=0.8,
                            label=f"{n} (SD {run.stats.sd_px:.4f})")
        ax[row, 0].plot(frames, result.true_along - result.true_along.mean(), "k--", lw=1.0, label="truth")
        ax[row, 0].set(xlabel="frame", ylabel="spacing - mean (px)",
                       title=f"{result.name}: spacing trace (priors {result.priors})")
        ax[row, 0].legend(fontsize=7, ncol=2)
        ax[row, 1].boxplot([result.runs[n].along - result.runs[n].along.mean() for n in names])
        ax[row, 1].set_xticks(range(1, len(names) + 1), names, rotation=30, fontsize=8)
        ax[row, 1].set(ylabel="spacing - mean (px)", title=f"{result.name}: spacing spread")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return Path(path)


def snr_figure(sweep: list[tuple[float, SequenceResult]], path: str | Path) -> Path:
    """Spacing RMSE per estimator against peak SNR, with the bound; writes ``path``."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 5))
    snrs = [s for s, _ in sweep]
    names = sorted({n for _, r in sweep for n in r.runs})
    for n in names:
        ax.plot(snrs, [r.runs[n].stats.rmse_px if n in r.runs else np.nan for _, r in sweep], "o-", label=n)
    ax.plot(snrs, [r.bound_px or np.nan for _, r in sweep], "k--", label="CRLB (spacing)")
    ax.set(yscale="log", xlabel="peak SNR (dB)", ylabel="spacing RMSE (px)", title="Simulated test: RMSE vs SNR")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return Path(path)


def write_all(out: Path, simulated: list[tuple[float, SequenceResult]], bench: list[SequenceResult],
              main_snr_db: float) -> list[Path]:
    """Every figure that the results allow, into ``out``; returns the paths written."""
    written: list[Path] = []
    main = [r for s, r in simulated if s == main_snr_db]
    if main:
        written.append(simulated_figure(main[0], out / "spacing-simulated.png"))
    if len(simulated) > 1:
        written.append(snr_figure(simulated, out / "spacing-snr.png"))
    if bench:
        written.append(bench_figure(bench, out / "spacing-bench.png"))
    return written
