#!/usr/bin/env python
"""Where a network's squared error sits: the share carried by its worst spots in one SNR range, and who they are.

For the test spots of a data set with peak SNR in ``[--snr-min, --snr-max)`` dB, prints the RMS and median
error of the estimator's position (the ratio to the bound with its 95 % bootstrap interval,
``estimator.evaluate.metrics.ratio_interval``), the share of the summed squared error carried by the worst
0.1 / 0.5 / 1 / 2 / 5 % of the spots with the RMS of the rest, the RMS against the bound per quartile of the
prior's norm ``|S|`` and per band of the offset of the spot's light (the truth moved by the tilt) from the window
centre (the larger axis; with the error's mean and RMS along the offset's direction, radial, and its RMS across it,
tangential: where part of the light falls outside the window, whether the estimator is biased towards the
centre or scatters along the cut direction; and, for an estimator with a sigma, the fraction of per-axis
errors within one sigma), and the worst ``--show`` spots (error, sigma, largest ``|S_i|``, offset of the
truth from the window centre). With ``--compare mle,net-paper`` the same spots are also estimated by those
estimators (same priors and azimuths), whose error on each listed spot and RMS on the worst 0.5 % of the
spots are printed beside the estimator's: whether another estimator locates the spots this one misses. A
median near the bound with an RMS far above it means a heavy tail, not a uniformly imprecise estimator.

    python scripts/net_tail_check.py [--data data/ds-ext150k] [--snr-min 30] [--snr-max 100] [--n 3000]
        [--estimator net] [--set net.checkpoint=PATH] [--show 10] [--compare mle,net-paper]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SHARES = (0.001, 0.005, 0.01, 0.02, 0.05)
OFFSET_BANDS = ((0.0, 2.0), (2.0, 4.0), (4.0, 6.0), (6.0, 8.0), (8.0, 16.0))
"""Bands (px) of the light's offset from the window centre (larger axis) in the offset table."""


def worst_count(fraction: float, n: int) -> int:
    """How many of ``n`` spots are "the worst ``fraction``" (at least one)."""
    return max(1, int(round(fraction * n)))


def tail_shares(squared: "np.ndarray", shares=SHARES) -> list[tuple[float, float, float]]:  # noqa: F821
    """``(fraction, share of the summed squared error, RMS of the rest)`` for the worst ``fraction`` of spots."""
    import numpy as np

    order = np.sort(squared)[::-1]
    total = order.sum()
    out = []
    for q in shares:
        k = worst_count(q, len(order))
        rest = order[k:]
        out.append((q, float(order[:k].sum() / total), float(np.sqrt(rest.mean())) if rest.size else float("nan")))
    return out


def radial_components(err: "np.ndarray", offset: "np.ndarray") -> tuple["np.ndarray", "np.ndarray"]:  # noqa: F821
    """Per spot, the error ``(B, 2)`` along the unit vector of ``offset`` ``(B, 2)`` (radial: positive
    away from the window centre) and across it (tangential, positive counter-clockwise); where the offset is
    0, along x and y."""
    import numpy as np

    norm = np.linalg.norm(offset, axis=1, keepdims=True)
    unit = np.where(norm > 0, offset / np.where(norm > 0, norm, 1.0), np.array([[1.0, 0.0]]))
    radial = (err * unit).sum(axis=1)
    tangential = err[:, 1] * unit[:, 0] - err[:, 0] * unit[:, 1]
    return radial, tangential


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data/ds-ext150k", help="data set folder (default data/ds-ext150k)")
    parser.add_argument("--snr-min", type=float, default=30.0, help="lowest peak SNR, dB (default 30)")
    parser.add_argument("--snr-max", type=float, default=100.0, help="peak SNR below this, dB (default 100)")
    parser.add_argument("--n", type=int, default=3000, help="at most this many spots (default 3000)")
    parser.add_argument("--estimator", default="net", help="registered estimator (default net)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME.KEY=VALUE",
                        help="estimator option, e.g. net.checkpoint=runs/net/best.pt (repeatable)")
    parser.add_argument("--show", type=int, default=10, help="worst spots listed (default 10)")
    parser.add_argument("--compare", default="", metavar="NAMES",
                        help="comma-separated estimators also run on the same spots, e.g. mle,net-paper (their "
                             "error on the worst spots is printed beside the estimator's; --set applies to them)")
    args = parser.parse_args(argv)
    if not args.snr_min < args.snr_max:
        parser.error(f"--snr-min {args.snr_min:g} must be below --snr-max {args.snr_max:g}")
    if args.n < 10:
        parser.error(f"--n {args.n}: must be >= 10")

    import numpy as np

    import estimator
    from estimator.evaluate.cli import parse_overrides
    from estimator.evaluate.conditions import dataset_config
    from estimator.evaluate.metrics import ratio_interval
    from estimator.evaluate.runner import bound_at_truth
    from estimator.net.inputs import tilt_shift_px
    from simulator.dataset.generate import spot_model
    from simulator.dataset.model import Dataset

    try:  # bad names, options, checkpoints and data folders: one line, exit 2, before any work
        overrides = parse_overrides(args.set)
        est = estimator.get(args.estimator, **overrides.get(args.estimator, {}))
        compare_names = [n.strip() for n in args.compare.split(",") if n.strip()]
        others = {n: estimator.get(n, **overrides.get(n, {})) for n in compare_names}
        data = Dataset.open(args.data)  # every shard below is read through its manifest and checked by sha256
        entries = data.entries("test")
    except (ValueError, OSError) as err:
        print(f"net_tail_check: {err}", file=sys.stderr)
        return 2
    keys = ("windows", "seidel", "truth_xy", "snr_db", "signal_e", "background_e", "read_noise_e", "azimuth_rad")
    parts: dict[str, list] = {k: [] for k in keys}
    for entry in entries:
        shard = data.load_shard(entry)
        keep = (shard["snr_db"] >= args.snr_min) & (shard["snr_db"] < args.snr_max)
        for k in keys:
            if k in shard:
                parts[k].append(shard[k][keep])
        if sum(len(w) for w in parts["windows"]) >= args.n:
            break
    spots = {k: np.concatenate(v)[:args.n] for k, v in parts.items() if v}
    if len(spots.get("windows", ())) == 0:
        parser.error(f"no test spot of {args.data} between {args.snr_min:g} and {args.snr_max:g} dB")
    azimuth = spots.get("azimuth_rad")
    windows = spots["windows"].astype(np.float64)
    result = est.estimate(windows, spots["seidel"], azimuth_rad=azimuth)
    err = result.xy - spots["truth_xy"]
    squared = (err ** 2).sum(axis=1)
    config = dataset_config(dict(data.manifest.config))
    sigma = bound_at_truth(spots, spot_model(config))
    crlb = float(np.sqrt((sigma ** 2).sum(axis=1).mean()))
    rms = float(np.sqrt(squared.mean()))
    ci = ratio_interval(squared, (sigma ** 2).sum(axis=1))
    ci_text = "" if ci is None else f", 95 % bootstrap interval {ci[0]:.2f}-{ci[1]:.2f}"
    print(f"{args.estimator} on {len(squared)} test spots of {args.data}, {args.snr_min:g}-{args.snr_max:g} dB: "
          f"RMS {rms:.4f} px ({rms / crlb:.2f} x the bound {crlb:.4f} px{ci_text}), "
          f"median error {np.median(np.sqrt(squared)):.4f} px")
    print("| worst | share of the squared error | RMS of the rest px | rest / bound |")
    print("|---|---|---|---|")
    for q, share, rest in tail_shares(squared):
        print(f"| {100 * q:g} % | {share:.3f} | {rest:.4f} | {rest / crlb:.2f} |")
    norm = np.linalg.norm(spots["seidel"], axis=1)
    edges = np.quantile(norm, [0.0, 0.25, 0.5, 0.75, 1.0])
    print("| quartile of the prior's norm |S| (rad) | spots | RMS px | RMS / their bound | share of the squared error |")
    print("|---|---|---|---|---|")
    for k in range(4):
        mask = (norm >= edges[k]) & ((norm < edges[k + 1]) if k < 3 else (norm <= edges[k + 1]))
        part = float(np.sqrt(squared[mask].mean()))
        bound = float(np.sqrt((sigma[mask] ** 2).sum(axis=1).mean()))
        print(f"| {edges[k]:.1f}-{edges[k + 1]:.1f} | {int(mask.sum())} | {part:.4f} | {part / bound:.2f} | "
              f"{squared[mask].sum() / squared.sum():.2f} |")
    other_errors = {}
    for name, other in others.items():
        xy = other.estimate(windows, spots["seidel"], azimuth_rad=azimuth).xy
        other_errors[name] = np.sqrt(((xy - spots["truth_xy"]) ** 2).sum(axis=1))
    phi = np.zeros(len(squared)) if azimuth is None else azimuth
    tilt = tilt_shift_px(spots["seidel"], phi, float(config.pixels_per_lambda_f_over_d))
    centre = (windows.shape[-1] - 1) / 2.0
    light = spots["truth_xy"] + tilt - centre
    band_of = np.abs(light).max(axis=1)
    radial, tangential = radial_components(err, light)
    within = None if result.sigma_xy is None else np.abs(err) <= result.sigma_xy
    columns = (["light's offset from the centre px", "spots", "RMS / their bound", "share of the squared error",
                "radial mean, RMS px", "tangential RMS px"] + ([] if within is None else ["coverage 1 sigma"])
               + [f"{n} RMS / bound" for n in other_errors])
    print("| " + " | ".join(columns) + " |")
    print("|" + "---|" * len(columns))
    for lo, hi in OFFSET_BANDS:
        mask = (band_of >= lo) & (band_of < hi)
        if not mask.any():
            continue
        bound2 = float((sigma[mask] ** 2).sum(axis=1).mean())
        cols = "".join(f" | {np.sqrt((e[mask] ** 2).mean() / bound2):.2f}" for e in other_errors.values())
        print(f"| {lo:g}-{hi:g} | {int(mask.sum())} | {np.sqrt(squared[mask].mean() / bound2):.2f} | "
              f"{squared[mask].sum() / squared.sum():.2f} | {radial[mask].mean():+.4f}, "
              f"{np.sqrt((radial[mask] ** 2).mean()):.4f} | {np.sqrt((tangential[mask] ** 2).mean()):.4f}"
              + ("" if within is None else f" | {within[mask].mean():.3f}") + f"{cols} |")
    worst = np.argsort(-squared)
    if other_errors:
        k = worst_count(0.005, len(squared))
        rms_of = {n: float(np.sqrt((e[worst[:k]] ** 2).mean())) for n, e in other_errors.items()}
        rms_all = {n: float(np.sqrt((e ** 2).mean())) for n, e in other_errors.items()}
        print(f"on the worst 0.5 % of {args.estimator}'s spots ({k}): RMS {args.estimator} "
              f"{float(np.sqrt(squared[worst[:k]].mean())):.4f} px, "
              + ", ".join(f"{n} {v:.4f} px" for n, v in rms_of.items())
              + "; on all: " + ", ".join(f"{n} {v:.4f} px ({v / crlb:.2f} x)" for n, v in rms_all.items()))
    extra = "".join(f" | {n} error px" for n in other_errors)
    print(f"worst {args.show}: error px | sigma x, y px | largest |S_i| rad | truth - centre px | flags{extra}")
    for i in worst[:args.show]:
        s = "-" if result.sigma_xy is None else f"{result.sigma_xy[i, 0]:.3f}, {result.sigma_xy[i, 1]:.3f}"
        off = spots["truth_xy"][i] - centre
        cols = "".join(f" | {e[i]:.3f}" for e in other_errors.values())
        print(f"{np.sqrt(squared[i]):.3f} | {s} | {np.abs(spots['seidel'][i]).max():.1f} | "
              f"({off[0]:+.1f}, {off[1]:+.1f}) | {int(result.flags[i])}{cols}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
