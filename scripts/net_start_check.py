#!/usr/bin/env python
"""How much of a robust network's error is its start's: faint test spots, error of the position against
the error of the thresholded start.

For the test spots of a data set below ``--snr-max`` dB (default 10: the faint bin), prints the RMS error
(px) of the robust start (the adaptive-threshold CoG, tilt removed) and of the network's position, and per
axis the correlation and least-squares slope of the network's error on the start's. A slope near 1 means
the start's scatter passes into the position unchanged (a network that cannot see the start; see
``NetConfig.start_input`` and docs/network.md); near 0, the network locates the spot on its own. For a
network with the start input it then gives the network a better start, the MLE's position (tilt added,
the start features set to match), and prints the RMS error of the positions that follow: if the network
locates the spot from the window, they barely change, and its misses are its own, not its start's.

    python scripts/net_start_check.py [--checkpoint estimator/net/checkpoints/net.pt] [--data data/ds50k]
        [--snr-max 10] [--n 800]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="estimator/net/checkpoints/net.pt", help="a robust checkpoint")
    parser.add_argument("--data", default="data/ds50k", help="data set folder (default data/ds50k)")
    parser.add_argument("--snr-max", type=float, default=10.0, help="spots below this peak SNR, dB (default 10)")
    parser.add_argument("--n", type=int, default=800, help="at most this many spots (default 800)")
    args = parser.parse_args(argv)

    import numpy as np

    from estimator.net.inputs import prepare
    from estimator.net.predict import NetPredictor
    from simulator.dataset.manifest import load_shard, read_manifest, split_entries

    predictor = NetPredictor(args.checkpoint)
    if predictor.design != "robust":
        parser.error(f"--checkpoint {args.checkpoint}: a {predictor.design!r} network has no robust start")
    manifest = read_manifest(args.data)
    parts: dict[str, list] = {"windows": [], "seidel": [], "truth_xy": [], "azimuth_rad": []}
    for entry in split_entries(manifest, "test", args.data):
        shard = load_shard(args.data, entry)
        keep = shard["snr_db"] < args.snr_max
        for key in ("windows", "seidel", "truth_xy"):
            parts[key].append(shard[key][keep])
        parts["azimuth_rad"].append(shard["azimuth_rad"][keep] if "azimuth_rad" in shard else np.zeros(keep.sum()))
        if sum(len(w) for w in parts["windows"]) >= args.n:
            break
    w, s, t, phi = (np.concatenate(parts[k])[:args.n] for k in ("windows", "seidel", "truth_xy", "azimuth_rad"))
    w = w.astype(np.float64)
    xy, _, _ = predictor.predict(w, s, phi)
    start_input = predictor.model.config.start_input
    start = prepare(w, s, phi, predictor.pixels_per_lambda_f_over_d, start_input=start_input)
    e_start, e_net = start.start_xy - start.tilt_xy - t, xy - t
    rms = lambda e: float(np.sqrt((e ** 2).sum(axis=1).mean()))  # noqa: E731
    print(f"{args.checkpoint}: {len(w)} test spots below {args.snr_max:g} dB of {args.data}")
    print(f"RMS error: start {rms(e_start):.3f} px, network {rms(e_net):.3f} px")
    for k, axis in enumerate("xy"):
        corr = float(np.corrcoef(e_start[:, k], e_net[:, k])[0, 1])
        slope = float(np.polyfit(e_start[:, k], e_net[:, k], 1)[0])
        print(f"{axis}: correlation {corr:.3f}, slope {slope:.3f} of the network's error on the start's")
    if start_input:
        import estimator
        from estimator.net.inputs import start_features
        from estimator.net.model import N_CONDITION_ROBUST

        mle = estimator.get("mle").estimate(w, s, azimuth_rad=phi).xy
        begin = mle + start.tilt_xy
        condition = start.condition.copy()
        condition[:, N_CONDITION_ROBUST:] = start_features(begin)
        raw = predictor.forward_prepared(start.windows, condition)
        e_swap = begin + raw[:, :2] - start.tilt_xy - t
        print(f"started at the MLE's position (RMS error {rms(mle - t):.3f} px) instead: network "
              f"{rms(e_swap):.3f} px (with its own start {rms(e_net):.3f} px)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
