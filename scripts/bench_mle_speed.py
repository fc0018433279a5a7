#!/usr/bin/env python
"""Accuracy versus time of the maximum-likelihood fit (``mle``) and its least-squares Gaussian peer.

Spots of the data set's range (Seidel uniform in +-4 pi, random azimuth, p = 1.5, w0/R = 0.4, 32 x 32,
2 e- background, 3 e- read noise, SNR uniform in 5 to 30 dB, positions within 5 px of the window centre)
rendered with the default spot model (N = 96, float32) and Poisson plus read noise. Each configuration
fits the same windows with the exact prior in one process (the fastest of three timed calls after a
warm-up, since Dr.Jit compiles per batch size); per configuration: batched fits per second and their
ratio to the peer's in the same run, RMSE / CRLB per SNR bin (the bound at the truth), coverage of the
1-sigma interval per axis overall and per bin, mean iterations, the start's RMSE, flags. Configurations
vary the stopping (``max_iter``, ``ltol``, ``xtol_px``), the start point (``start``), the damping, the
forward model (``forward``), the pupil samples, sub-pixel rule and Dr.Jit precision of the fit's model and
the batch size; the default's single-window latency is timed too. The peer is
``scipy.optimize.least_squares`` (MINPACK ``lm``, analytic Jacobian) of the pixel-integrated elliptical
Gaussian of ``estimator.gfit``, one window per call, from the adaptive-threshold centroid start, with the
sigma of ``estimator.gfit``.

    python scripts/bench_mle_speed.py [--n 1500] [--seed 0] [--out docs/benchmarks/mle-speed]
        [--configs default,shift,...] [--peer-n 500] [--single-n 100]

Writes ``OUT.json``, ``OUT.md`` and ``OUT.png``; the machine record (CPU, cores, load average before and
after) goes into the JSON and the table's header, since every rate depends on what else runs.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.harness import Timer, load_average, machine_record, write_report  # noqa: E402
from estimator.bound import crlb  # noqa: E402
from estimator.classic import AdaptiveThresholdCoG  # noqa: E402
from estimator.gfit import GaussianFit, gaussian_profile  # noqa: E402
from estimator.mle import MaximumLikelihood  # noqa: E402
from simulator.detector.snr import peak_fraction_of, photons_for_snr  # noqa: E402
from simulator.optics import Numerics, SpotModel  # noqa: E402

BINS = ((5, 10), (10, 15), (15, 20), (20, 25), (25, 30))
BACKGROUND, READ_NOISE = 2.0, 3.0

CONFIGS = {
    "default": {},
    "full model ltol 1e-6": {"forward": "full", "ltol": 1e-6},
    "full model": {"forward": "full"},
    "shift": {"forward": "shift"},
    "ltol 1e-6": {"ltol": 1e-6},
    "ltol 1e-3": {"ltol": 1e-3},
    "max_iter 2": {"max_iter": 2},
    "max_iter 4": {"max_iter": 4},
    "xtol 1e-3": {"xtol_px": 1e-3},
    "start cog": {"start": "cog"},
    "start correlation": {"start": "correlation"},
    "start atcog": {"start": "atcog"},
    "start windowed": {"start": "windowed"},
    "start net": {"start": "net"},
    "damping 1e-1": {"damping": 1e-1},
    "damping 1e-6": {"damping": 1e-6},
    "N 64": {"numerics": Numerics(pupil_samples=64)},
    "N 128": {"numerics": Numerics(pupil_samples=128)},
    "midpoint q 3": {"numerics": Numerics(subpixel=3, subpixel_rule="midpoint")},
    "float64": {"numerics": Numerics(dtype="float64")},
    "batch 64": {"batch_size": 64},
    "batch 1024": {"batch_size": 1024},
}


def make_spots(n: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    model = SpotModel(1.5, 0.4)
    seidel = rng.uniform(-4 * math.pi, 4 * math.pi, (n, 5))
    azimuth = rng.uniform(-math.pi, math.pi, n)
    truth = 15.5 + rng.uniform(-5.0, 5.0, (n, 2))
    snr = rng.uniform(5.0, 30.0, n)
    image = model(seidel, truth, azimuth)
    flux = photons_for_snr(snr, peak_fraction_of(image), BACKGROUND, READ_NOISE)
    windows = rng.poisson(flux[:, None, None] * image + BACKGROUND) + rng.normal(0.0, READ_NOISE, image.shape)
    bound = crlb(seidel, truth, flux, BACKGROUND, READ_NOISE, model=model, azimuth_rad=azimuth)
    return dict(seidel=seidel, azimuth=azimuth, truth=truth, snr=snr, flux=flux, windows=windows,
                sigma=np.stack([bound.sigma_x, bound.sigma_y], axis=1), sigma_r=np.asarray(bound.sigma_r))


def summarise(xy: np.ndarray, sigma_xy: np.ndarray, flags: np.ndarray, spots: dict, seconds: float) -> dict:
    err = xy - spots["truth"]
    ok = flags == 0
    rows = []
    for lo, hi in BINS:
        sel = ok & (spots["snr"] >= lo) & (spots["snr"] < hi)
        if not sel.any():
            rows.append({"snr_db": [lo, hi], "n": 0})
            continue
        rmse = float(np.sqrt((err[sel] ** 2).sum(axis=1).mean()))
        bound = float(np.sqrt((spots["sigma_r"][sel] ** 2).mean()))
        zb = np.abs(err[sel]) / sigma_xy[sel]
        rows.append({"snr_db": [lo, hi], "n": int(sel.sum()), "rmse_px": rmse, "crlb_px": bound,
                     "ratio": rmse / bound, "se": 1.0 / math.sqrt(2 * sel.sum()),
                     "coverage_1sigma": float((zb <= 1.0).mean())})
    z = np.abs(err[ok]) / sigma_xy[ok]
    return {"fits_per_s": len(xy) / seconds, "seconds": seconds, "n": len(xy), "unflagged": int(ok.sum()),
            "flag_counts": {str(int(v)): int(c) for v, c in zip(*np.unique(flags, return_counts=True))},
            "coverage_1sigma": float((z <= 1.0).mean()) if ok.any() else None,
            "worst_ratio": max((r["ratio"] for r in rows if r["n"]), default=None), "by_snr_bin": rows}


def run_mle(options: dict, spots: dict, repeats: int = 3) -> dict:
    """One configuration on every spot: the fastest of ``repeats`` timed calls after a warm-up (Dr.Jit
    compiles per batch size), or the reason it cannot fit these spots."""
    est = MaximumLikelihood(**options)
    w, s, a = spots["windows"], spots["seidel"], spots["azimuth"]
    try:
        est.fit(w, s, azimuth_rad=a)
    except ValueError as err:        # e.g. a pupil grid too coarse for the priors
        return {"error": str(err)[:120], "n": len(w)}
    seconds = math.inf
    for _ in range(repeats):
        with Timer() as clock:
            fit = est.fit(w, s, azimuth_rad=a)
        seconds = min(seconds, clock.wall_s)
    sigma = np.sqrt(np.stack([fit.covariance[:, 0, 0], fit.covariance[:, 1, 1]], axis=1))
    out = summarise(fit.theta[:, :2], sigma, fit.flags, spots, seconds)
    out["mean_iterations"] = float(fit.iterations.mean())
    out["start_rmse_px"] = float(np.sqrt(((fit.start[:, :2] - spots["truth"]) ** 2).sum(axis=1).mean()))
    out["pupil_samples"] = est.model.pupil_samples
    return out


def single_spot_latency(spots: dict, n: int) -> dict:
    """The default fit called with one window at a time (after a warm-up): median and 90th percentile of
    the wall time per call, ms."""
    est = MaximumLikelihood()
    w, s, a = spots["windows"], spots["seidel"], spots["azimuth"]
    est.fit(w[:1], s[:1], azimuth_rad=a[:1])
    times = []
    for k in range(min(n, len(w))):
        with Timer() as clock:
            est.fit(w[k:k + 1], s[k:k + 1], azimuth_rad=a[k:k + 1])
        times.append(clock.wall_s * 1e3)
    return {"n": len(times), "median_ms": float(np.median(times)), "p90_ms": float(np.percentile(times, 90)),
            "fits_per_s": float(1e3 / np.median(times))}


def gaussian_peer(windows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``least_squares(method="lm")`` per window on the elliptical pixel-integrated Gaussian."""
    from scipy.optimize import least_squares

    n, h, w = windows.shape
    clock = Timer().start()
    start = AdaptiveThresholdCoG()._estimate_local(windows, None)
    p0 = GaussianFit()._initial(windows, start.xy)
    xy, sigma, flags = start.xy.copy(), np.full((n, 2), np.inf), start.flags.copy()
    for k in np.flatnonzero(start.flags == 0):
        data = windows[k]

        def parts(p):
            ex, ex_c, ex_l = gaussian_profile(p[None, 0], p[None, 2], w)
            ey, ey_c, ey_l = gaussian_profile(p[None, 1], p[None, 3], h)
            return ex[0], ex_c[0], ex_l[0], ey[0], ey_c[0], ey_l[0]

        def resid(p):
            ex, _, _, ey, _, _ = parts(p)
            return (p[4] * np.outer(ey, ex) + p[5] - data).ravel()

        def jac(p):
            ex, ex_c, ex_l, ey, ey_c, ey_l = parts(p)
            a = p[4]
            cols = [a * np.outer(ey, ex_c), a * np.outer(ey_c, ex), a * np.outer(ey, ex_l),
                    a * np.outer(ey_l, ex), np.outer(ey, ex), np.ones((h, w))]
            return np.stack([c.ravel() for c in cols], axis=1)

        res = least_squares(resid, p0[k], jac=jac, method="lm")
        inside = -0.5 <= res.x[0] <= w - 0.5 and -0.5 <= res.x[1] <= h - 0.5
        if not (res.success and np.all(np.isfinite(res.x)) and res.x[4] > 0 and inside):
            flags[k] = 2
            continue
        xy[k] = res.x[:2]
        j = res.jac
        cost = float(res.fun @ res.fun)
        with np.errstate(invalid="ignore", divide="ignore"):
            cov = np.linalg.pinv(j.T @ j) * cost / max(h * w - 6, 1)
        sigma[k] = np.sqrt(np.abs(np.diagonal(cov)[:2]))
    return xy, sigma, flags, clock.stop().wall_s


def run_peer(spots: dict, n_peer: int) -> dict:
    sub = {k: v[:n_peer] for k, v in spots.items()}
    gaussian_peer(sub["windows"][:4])
    xy, sigma, flags, seconds = gaussian_peer(sub["windows"])
    out = summarise(xy, sigma, flags, sub, seconds)
    with Timer() as clock:
        est = GaussianFit()
        res = est.estimate(sub["windows"])
    out["batched_gfit_fits_per_s"] = n_peer / clock.wall_s
    out["batched_gfit_max_diff_px"] = float(np.nanmax(np.abs(np.where(
        (res.flags == 0)[:, None] & (flags == 0)[:, None], res.xy - xy, 0.0))))
    return out


PEER = "scipy least_squares Gaussian"
DEFAULT_LAST = "default, timed again last"


def format_markdown(report: dict) -> str:
    m = report["machine"]
    peer = report["configs"].get(PEER, {}).get("fits_per_s")
    lines = [f"# MLE accuracy versus time ({report['n']} spots, seed {report['seed']})", "",
             f"Machine: {m.get('cpu_model')}, {m.get('cores')} cores, load average before "
             f"{report['load_before']} and after {report['load_after']} (rates depend on the load; the ratio "
             "to the peer is measured in the same run).", "",
             f"Command: `{report['command']}`", "",
             "| configuration | fits/s | x peer | mean iter | start RMSE px | worst RMSE/CRLB | coverage 1 sigma | unflagged |",
             "|---|---|---|---|---|---|---|---|"]
    for name, r in report["configs"].items():
        if "error" in r:
            lines.append(f"| {name} | - | - | - | - | {r['error']} | - | - |")
            continue
        ratio = f"{r['fits_per_s'] / peer:.2f}" if peer else "-"
        lines.append(f"| {name} | {r['fits_per_s']:.1f} | {ratio} | {r.get('mean_iterations', float('nan')):.2f} | "
                     f"{r.get('start_rmse_px', float('nan')):.3f} | {r['worst_ratio'] or float('nan'):.3f} | "
                     f"{r['coverage_1sigma'] or float('nan'):.3f} | {r['unflagged']}/{r['n']} |")
    peer_row = report["configs"].get(PEER, {})
    if "fits_per_s_first" in peer_row:
        lines += ["", f"The peer was timed first ({peer_row['fits_per_s_first']:.1f} fits/s) and last "
                  f"({peer_row['fits_per_s_last']:.1f}), its ratio column uses the mean; the default was timed "
                  f"first and again last ({report['configs'].get(DEFAULT_LAST, {}).get('fits_per_s', float('nan')):.1f} "
                  "fits/s): the spread of each pair is the machine's speed drift over the run."]
    lat = report.get("single_spot")
    if lat:
        lines += ["", f"Single-spot latency of the default (one window per call, {lat['n']} calls): median "
                  f"{lat['median_ms']:.2f} ms, 90th percentile {lat['p90_ms']:.2f} ms ({lat['fits_per_s']:.0f} fits/s)."]
    lines += ["", "RMSE / CRLB per SNR bin (dB; the bound at the truth, unflagged spots):", "",
              "| configuration | " + " | ".join(f"{lo}-{hi}" for lo, hi in BINS) + " | coverage per bin |",
              "|---|" + "---|" * (len(BINS) + 1)]
    for name, r in report["configs"].items():
        if "error" in r:
            continue
        cells = [f"{b['ratio']:.3f}" if b["n"] else "-" for b in r["by_snr_bin"]]
        cover = " / ".join(f"{b['coverage_1sigma']:.3f}" for b in r["by_snr_bin"] if b.get("coverage_1sigma") is not None)
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {cover or '-'} |")
    lines.append("")
    return "\n".join(lines)


def plot(report: dict):
    """The figure: worst RMSE / CRLB against the time per fit of each configuration."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    markers = "osD^v<>ph*X"
    for k, (name, r) in enumerate(report["configs"].items()):
        if "error" in r or r["worst_ratio"] is None or r["worst_ratio"] > 3 or r["unflagged"] < 0.9 * r["n"]:
            continue                  # the peer's ratio is off the scale; most spots flagged: no RMSE to show
        ax.scatter(1e3 / r["fits_per_s"], r["worst_ratio"], label=name, marker=markers[k % len(markers)])
    ax.axhline(1.05, color="grey", lw=0.8, ls="--")
    peer = report["configs"].get(PEER)
    if peer:
        ax.axvline(1e3 / peer["fits_per_s"], color="grey", lw=0.8, ls=":")
        ax.text(1e3 / peer["fits_per_s"], ax.get_ylim()[1], " peer (scipy Gaussian fit)", fontsize=7, va="top")
    ax.set_xscale("log")
    ax.set_ylim(0.95, 1.15)
    ax.set_xlabel("ms per fit (batched)")
    ax.set_ylabel("worst RMSE / CRLB over SNR bins")
    ax.set_title("mle configurations on the data set's spots")
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    return fig


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=1500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks" / "mle-speed"))
    ap.add_argument("--configs", default=",".join(CONFIGS), help="comma-separated names of " + ", ".join(CONFIGS))
    ap.add_argument("--peer-n", type=int, default=500, help="windows for the scipy peer (0: none)")
    ap.add_argument("--single-n", type=int, default=100, help="single-window calls for the latency (0: none)")
    ap.add_argument("--from-json", metavar="JSON", help="rewrite OUT.md and OUT.png from this report; no fits")
    args = ap.parse_args(argv)
    out = Path(args.out).with_suffix("")
    if args.from_json:
        import json

        try:
            report = json.loads(Path(args.from_json).read_text())
        except (OSError, ValueError) as err:
            print(f"--from-json {args.from_json}: cannot read the report: {err}", file=sys.stderr)
            return 2
        write_report(out.parent, out.name, report, format_markdown(report), figures={f"{out.name}.png": plot(report)},
                     indent=1, default=str)
        return 0
    names = [c for c in args.configs.split(",") if c]
    unknown = [c for c in names if c not in CONFIGS]
    if unknown:
        ap.error(f"unknown configurations {unknown}; known: {list(CONFIGS)}")
    machine = machine_record(libraries=("drjit", "torch"))
    spots = make_spots(args.n, args.seed)
    report = {"n": args.n, "seed": args.seed, "machine": machine, "load_before": machine["load_average_1_5_15"],
              "command": " ".join(["python scripts/bench_mle_speed.py"] + list(argv if argv is not None else sys.argv[1:])),
              "configs": {}}
    # The peer is timed first and last and the default again at the end: the speed of a shared machine
    # drifts during a run, and the two timings of each bracket the drift (the ratio uses their mean).
    peer_first = run_peer(spots, min(args.peer_n, args.n)) if args.peer_n > 0 else None
    for name in names:
        report["configs"][name] = run_mle(CONFIGS[name], spots)
        print(f"{name}: {report['configs'][name].get('fits_per_s', 0.0):.1f} fits/s", flush=True)
    if "default" in names:
        report["configs"][DEFAULT_LAST] = run_mle(CONFIGS["default"], spots)
    if peer_first is not None:
        peer = run_peer(spots, min(args.peer_n, args.n))
        peer["fits_per_s_first"], peer["fits_per_s_last"] = peer_first["fits_per_s"], peer["fits_per_s"]
        peer["fits_per_s"] = 0.5 * (peer_first["fits_per_s"] + peer["fits_per_s"])
        report["configs"][PEER] = peer
    if args.single_n > 0:
        report["single_spot"] = single_spot_latency(spots, args.single_n)
    report["load_after"] = load_average()
    write_report(out.parent, out.name, report, format_markdown(report), figures={f"{out.name}.png": plot(report)},
                 indent=1, default=str)
    print(format_markdown(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
