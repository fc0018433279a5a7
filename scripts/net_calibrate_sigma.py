#!/usr/bin/env python
"""Fit the sigma calibration of a robust network on validation splits and check it on the test splits.

Runs the network (its own sigma, ``sigma_calibration="off"``) on the first ``--n`` spots of the ``--split``
split of each ``--data`` set, fits :class:`estimator.net.calibration.SigmaCalibration` on the unflagged
ones (factors over the window's SNR proxy and border noise, module notes there), writes it next to the
checkpoint (``<stem>.sigma-calibration.json``, with the checkpoint's SHA-256 and each set's manifest
SHA-256), then prints the one-sigma coverage per SNR bin of each set's test split (first ``--n-test``
spots) before and after. The test splits are only read to report; nothing is fitted on them.

    python scripts/net_calibrate_sigma.py [--checkpoint estimator/net/checkpoints/net.pt]
        [--data data/ds-ext150k --data data/ds50k] [--n 15000 7500] [--n-test 7500] [--overwrite]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SNR_EDGES_DB = (10.0, 15.0, 20.0, 25.0, 30.0, 35.0)
NOISE_EDGES_E = (3.5, 6.0, 9.0)
REPORT_BINS_DB = (5, 10, 15, 20, 25, 30, 45)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=str(ROOT / "estimator" / "net" / "checkpoints" / "net.pt"))
    ap.add_argument("--data", action="append", default=None, help="data set folder (repeatable; default "
                    "data/ds-ext150k and data/ds50k)")
    ap.add_argument("--split", default="val", choices=("train", "val"), help="split to fit on (default val)")
    ap.add_argument("--n", type=int, nargs="+", default=None, help="spots of each set's split (default 15000 7500)")
    ap.add_argument("--n-test", type=int, default=7500, help="test spots of each set for the report (0: none)")
    ap.add_argument("--out", default=None, help="calibration file (default next to the checkpoint)")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing calibration file")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    data = args.data or ["data/ds-ext150k", "data/ds50k"]
    counts = args.n or ([15000, 7500] if args.data is None else [15000] * len(data))
    if len(counts) != len(data) or min(counts) < 1:
        ap.error(f"--n {counts}: one count >= 1 per --data ({len(data)} given)")
    if args.n_test < 0:
        ap.error(f"--n-test {args.n_test}: must be >= 0")
    checkpoint = Path(args.checkpoint)
    if not checkpoint.is_file():
        ap.error(f"--checkpoint {checkpoint}: no such file")
    from estimator.net.calibration import calibration_path

    out = Path(args.out) if args.out else calibration_path(checkpoint)
    if out.exists() and not args.overwrite:
        ap.error(f"{out} exists: pass --overwrite to replace it")
    for d in data:
        if not (Path(d) / "manifest.json").is_file():
            ap.error(f"--data {d}: no data set there (make it with `doublespot dataset`, docs/dataset.md)")

    import numpy as np
    import torch

    import estimator
    from estimator.net.calibration import SigmaCalibration
    from simulator.dataset import load_split
    from simulator.dataset.model import Dataset
    from simulator.io.atomic import atomic_write_bytes, file_sha256

    torch.set_num_threads(args.threads)
    net = estimator.get("net", checkpoint=str(checkpoint), sigma_calibration="off")

    def run(path: str, split: str, n: int):
        d = load_split(path, split)
        d = {k: v[:n] for k, v in d.items()}
        windows = d["windows"].astype(np.float64)
        r = net.estimate(windows, d["seidel"], azimuth_rad=d.get("azimuth_rad"))
        ok = r.flags == 0
        return windows[ok], (r.xy - d["truth_xy"])[ok], r.sigma_xy[ok], d["snr_db"][ok]

    parts = [run(d, args.split, n) for d, n in zip(data, counts)]
    windows, errors, sigma = (np.concatenate([p[i] for p in parts]) for i in range(3))
    provenance = {"data": [{"path": d, "split": args.split, "spots": int(len(p[0])),
                            "manifest_sha256": Dataset.open(d).manifest_sha256} for d, p in zip(data, parts)],
                  "command": " ".join(["python scripts/net_calibrate_sigma.py"] + list(argv if argv is not None
                                                                                      else sys.argv[1:]))}
    cal = SigmaCalibration.fit(windows, errors, sigma, SNR_EDGES_DB, NOISE_EDGES_E, file_sha256(checkpoint), provenance)
    atomic_write_bytes(out, cal.to_json().encode())
    print(f"wrote {out}: {len(windows)} {args.split} spots, factors "
          f"{np.round(np.asarray(cal.factors), 2).tolist()}")
    if args.n_test:
        print("one-sigma coverage per axis on the test splits, own sigma -> calibrated (target 0.683 +- 0.03):")
        for d in data:
            w, e, s, snr = run(d, "test", args.n_test)
            z0, z1 = np.abs(e / s), np.abs(e / cal.apply(w, s))
            cells = []
            for lo, hi in zip(REPORT_BINS_DB[:-1], REPORT_BINS_DB[1:]):
                sel = (snr >= lo) & (snr < hi)
                if sel.any():
                    cells.append(f"{lo}-{hi} dB {np.mean(z0[sel] <= 1):.3f} -> {np.mean(z1[sel] <= 1):.3f}")
            print(f"  {d}: all {np.mean(z0 <= 1):.3f} -> {np.mean(z1 <= 1):.3f}; " + "; ".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
