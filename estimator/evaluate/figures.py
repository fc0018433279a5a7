"""Figures of the accuracy-versus-time report (matplotlib, Agg back-end, PNG).

- ``accuracy-vs-time-pareto.png``: RMSE against microseconds per spot (log x), one labelled point per
  estimator, the Pareto front joined.
- ``accuracy-vs-time-kde.png``: the paper's Figure 3(2): a 2-D Gaussian kernel density estimate
  (``scipy.stats.gaussian_kde``, Scott's bandwidth) of the errors ``(dx, dy)``, one panel per estimator,
  all on the same axes.
- ``accuracy-vs-time-cdf.png``: the paper's Figure 3(3): the empirical CDF of the distance error ``|e|``
  per estimator, the 0.05 px threshold dash-dotted.
- ``accuracy-vs-time-snr.png``: RMSE and RMSE / CRLB per SNR bin, the bound drawn.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from simulator.io.atomic import save_figure

__all__ = ["pareto_plot", "kde_panels", "cdf_plot", "snr_plot", "write_figures", "CDF_THRESHOLD_PX"]

CDF_THRESHOLD_PX = 0.05
"""The paper's high-precision threshold (Figure 3(3))."""


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def pareto_plot(report: dict, path: str | Path) -> Path:
    """Error against time per spot; the Pareto front drawn as a step line."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10, 4.8))
    ests = report["estimators"]
    front = set(report["pareto_front"])
    # Labels alternate above and below the points, in order of time, so neighbours do not overlap.
    offsets = ((6, 6), (6, -13), (6, 16), (6, -23))
    for k, name in enumerate(sorted(ests, key=lambda n: ests[n]["us_per_spot"])):
        r, on = ests[name], name in front
        ax.scatter(r["us_per_spot"], r["rmse_px"], s=60 if on else 45, marker="o" if on else "s",
                   color=f"C{k % 10}", edgecolor="k" if on else "none", zorder=3,
                   label=f"{name}: {r['rmse_px']:.3g} px, {r['us_per_spot']:.3g} us{' (front)' if on else ''}")
        ax.annotate(name, (r["us_per_spot"], r["rmse_px"]), textcoords="offset points",
                    xytext=offsets[k % len(offsets)], fontsize=8)
    pts = sorted((ests[n]["us_per_spot"], ests[n]["rmse_px"]) for n in front)
    if pts:
        ax.step([p[0] for p in pts], [p[1] for p in pts], where="post", color="0.4", lw=1, label="Pareto front")
    crlb = next(iter(ests.values()))["crlb_px"] if ests else None
    if crlb:
        ax.axhline(crlb, color="k", ls="--", lw=1, label=f"CRLB {crlb:.3f} px")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("time per spot, batched (microseconds, this machine)")
    ax.set_ylabel("RMSE (px)")
    ax.set_title(f"Accuracy versus time ({report['data']['split']}, n = {report['data']['n']})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)
    return Path(path)


def kde_panels(errors: dict[str, np.ndarray], path: str | Path, rng: np.random.Generator,
               max_points: int = 3000, grid: int = 121) -> Path:
    """2-D KDE of ``(dx, dy)`` per estimator on common axes (+-L px, L the largest 99th percentile of
    ``|dx|, |dy|`` over the estimators); at most ``max_points`` errors per estimator (a seeded subset)."""
    from scipy.stats import gaussian_kde

    plt = _pyplot()
    names = list(errors)
    cols = min(4, max(1, len(names)))
    rows = max(1, math.ceil(len(names) / cols))
    lim = max([float(np.quantile(np.abs(e), 0.99)) for e in errors.values() if e.size] + [1e-3])
    axis = np.linspace(-lim, lim, grid)
    gx, gy = np.meshgrid(axis, axis)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.0 * rows), squeeze=False)
    for ax, name in zip(axes.ravel(), names):
        e = errors[name]
        if e.shape[0] > max_points:
            e = e[np.sort(rng.choice(e.shape[0], max_points, replace=False))]
        try:
            density = gaussian_kde(e.T)(np.vstack([gx.ravel(), gy.ravel()])).reshape(gx.shape)
            ax.contourf(gx, gy, density, levels=12, cmap="viridis")
        except (np.linalg.LinAlgError, ValueError):  # too few or degenerate errors: show the points
            ax.plot(e[:, 0], e[:, 1], ".", ms=2)
        ax.axhline(0, color="w", lw=0.5)
        ax.axvline(0, color="w", lw=0.5)
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        rmse = float(np.sqrt(np.mean((errors[name] ** 2).sum(axis=1)))) if errors[name].size else float("nan")
        ax.set_title(f"{name} (RMSE {rmse:.3g} px)", fontsize=10)
        ax.set_xlabel("dx (px)", fontsize=8)
        ax.set_ylabel("dy (px)", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(names):]:
        ax.axis("off")
    fig.suptitle("2-D error density (Gaussian KDE), common axes", fontsize=11)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return Path(path)


def cdf_plot(errors: dict[str, np.ndarray], path: str | Path, threshold_px: float = CDF_THRESHOLD_PX) -> Path:
    """Empirical CDF of ``|e|`` per estimator (log x), the threshold as a dash-dotted line."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k, (name, e) in enumerate(errors.items()):
        d = np.sort(np.hypot(e[:, 0], e[:, 1]))
        if d.size:
            ax.step(np.maximum(d, 1e-5), np.arange(1, d.size + 1) / d.size, where="post", label=name,
                    color=f"C{k % 10}", ls="-" if k < 10 else "--")
    ax.axvline(threshold_px, color="k", ls="-.", lw=1.2, label=f"{threshold_px:g} px")
    ax.set_xscale("log")
    ax.set_xlabel("distance error |estimate - truth| (px)")
    ax.set_ylabel("cumulative fraction of spots")
    ax.set_ylim(0, 1.01)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title("Error CDF")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)
    return Path(path)


def snr_plot(report: dict, path: str | Path) -> Path:
    """RMSE (log y) and RMSE / CRLB per SNR bin, at the bin centres."""
    plt = _pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    crlb_drawn = False
    for k, (name, r) in enumerate(report["estimators"].items()):
        bins = r["by_snr_bin"]
        x = [0.5 * (b["snr_db_lo"] + b["snr_db_hi"]) for b in bins]
        y = [b["rmse_px"] if b["rmse_px"] is not None else np.nan for b in bins]
        q = [b["rmse_over_crlb"] if b["rmse_over_crlb"] is not None else np.nan for b in bins]
        a1.plot(x, y, "o-", label=name, color=f"C{k % 10}")
        a2.plot(x, q, "o-", label=name, color=f"C{k % 10}")
        if not crlb_drawn:
            c = [b["crlb_px"] if b["crlb_px"] is not None else np.nan for b in bins]
            a1.plot(x, c, "k--", lw=1.5, label="CRLB")
            crlb_drawn = True
    a2.axhline(1.0, color="k", ls="--", lw=1)
    for ax, label in ((a1, "RMSE (px)"), (a2, "RMSE / CRLB")):
        ax.set_yscale("log")
        ax.set_xlabel("peak SNR bin centre (dB)")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    a1.legend(fontsize=8)
    fig.suptitle("Accuracy per SNR bin against the Cramer-Rao bound")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)
    return Path(path)


def write_figures(report: dict, errors: dict[str, np.ndarray], out_dir: str | Path, stem: str,
                  rng: np.random.Generator) -> list[Path]:
    """All four figures as ``out_dir/{stem}-{pareto,kde,cdf,snr}.png``; returns their paths (none when
    no estimator ran)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not report["estimators"]:
        return []
    return [
        pareto_plot(report, out / f"{stem}-pareto.png"),
        kde_panels(errors, out / f"{stem}-kde.png", rng),
        cdf_plot(errors, out / f"{stem}-cdf.png"),
        snr_plot(report, out / f"{stem}-snr.png"),
    ]
