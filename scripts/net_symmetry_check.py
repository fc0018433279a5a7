#!/usr/bin/env python
"""How much of a robust network's error is its own approximation error: averaging over the window's symmetries.

The spot model and the noise are symmetric under the eight mirror and quarter-turn maps of the square
window (the dihedral group D4), applied with the field azimuth that maps with them: a window mirrored in x
is the spot at azimuth ``pi - phi`` (same field-frame prior), mirrored in y at ``-phi``, transposed at
``pi/2 - phi``; positions map back by ``x -> 31 - x``, ``y -> 31 - y`` or ``x <-> y``. A perfect estimator
gives the same answer on every image; a network gives eight answers whose spread is its own error, not the
noise's. This prints, per SNR bin of the test spots, RMSE / CRLB of the network alone and of the mean
over 2, 4 and 8 images (with the time per spot), so the share of the error that averaging removes is
measured, not guessed.

    python scripts/net_symmetry_check.py [--checkpoint estimator/net/checkpoints/net.pt] [--data data/ds-ext150k]
        [--n 2000] [--threads 2]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

#: (mirror x, mirror y, transpose), in the order the group sizes 1, 2, 4, 8 take them.
MAPS = ((False, False, False), (True, False, False), (False, True, False), (True, True, False),
        (False, False, True), (True, False, True), (False, True, True), (True, True, True))


def transform(windows, phi, mirror_x: bool, mirror_y: bool, swap: bool):
    """Windows ``(B, H, W)`` [row, col] and azimuths under one map: transpose first, then the mirrors."""
    import numpy as np

    w, a = windows, np.asarray(phi, dtype=np.float64)
    if swap:
        w, a = np.swapaxes(w, 1, 2), np.pi / 2 - a
    if mirror_x:
        w, a = w[:, :, ::-1], np.pi - a
    if mirror_y:
        w, a = w[:, ::-1, :], -a
    return np.ascontiguousarray(w), a


def untransform(xy, size: int, mirror_x: bool, mirror_y: bool, swap: bool):
    """Positions ``(B, 2)`` (x = column, y = row) found on a mapped window, in the original window's pixels."""
    out = xy.copy()
    if mirror_y:
        out[:, 1] = size - 1 - out[:, 1]
    if mirror_x:
        out[:, 0] = size - 1 - out[:, 0]
    if swap:
        out = out[:, ::-1].copy()
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="estimator/net/checkpoints/net.pt", help="a robust checkpoint")
    parser.add_argument("--data", default="data/ds-ext150k", help="data set folder (default data/ds-ext150k)")
    parser.add_argument("--n", type=int, default=2000, help="first N test spots (default 2000)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    args = parser.parse_args(argv)
    if args.n < 1:
        parser.error(f"--n {args.n}: must be >= 1")

    import numpy as np
    import torch

    from estimator.evaluate import metrics
    from estimator.evaluate.conditions import dataset_config
    from estimator.evaluate.runner import bound_at_truth
    from estimator.net.predict import NetPredictor
    from simulator.dataset import load_split
    from simulator.dataset.generate import spot_model
    from simulator.dataset.model import Dataset

    torch.set_num_threads(args.threads)
    predictor = NetPredictor(args.checkpoint)
    if predictor.design != "robust":
        parser.error(f"--checkpoint {args.checkpoint}: a {predictor.design!r} network has no azimuth input")
    config = dataset_config(Dataset.open(args.data).manifest.config)
    data = {k: v[:args.n] for k, v in load_split(args.data, "test").items()}
    n = data["windows"].shape[0]
    phi = data.get("azimuth_rad", np.zeros(n))
    windows = data["windows"].astype(np.float64)
    size = windows.shape[-1]
    sigma_crlb = bound_at_truth(data, spot_model(config))
    edges = metrics.snr_edges_for(float(config.snr_db_range[1]))

    estimates, seconds = [], []
    for mx, my, sw in MAPS:
        w, a = transform(windows, phi, mx, my, sw)
        t0 = time.perf_counter()
        xy, _, _ = predictor.predict(w, data["seidel"], a)
        seconds.append(time.perf_counter() - t0)
        estimates.append(untransform(xy, size, mx, my, sw))
    print(f"{args.checkpoint} on the first {n} test spots of {args.data}; {args.threads} torch threads")
    head = " | ".join(f"{lo:g}-{hi:g} dB" for lo, hi in zip(edges[:-1], edges[1:]))
    print(f"| images averaged | overall | {head} | us/spot |")
    print("|---" * (len(edges) + 2) + "|")
    for k in (1, 2, 4, 8):
        err = np.mean(estimates[:k], axis=0) - data["truth_xy"]
        overall = metrics.error_summary(err, sigma_crlb)["rmse_over_crlb"]
        bins = metrics.by_snr_bin(err, sigma_crlb, data["snr_db"], edges)
        cells = " | ".join(f"{b['rmse_over_crlb']:.3f}" if b["n"] else "-" for b in bins)
        print(f"| {k} | {overall:.3f} | {cells} | {1e6 * sum(seconds[:k]) / n:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
