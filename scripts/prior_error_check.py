#!/usr/bin/env python
"""What a small calibration error of the Seidel prior costs at high SNR, for the MLE and the networks.

On the bright test spots of a data set (peak SNR above ``--snr-min``), prints RMSE / CRLB of each
estimator given the exact prior and priors perturbed as the paper's eq. 8 (``S_i (1 + gamma eps)``, eps ~
N(0, 1)) with small ``gamma``. The MLE with a 1 % prior error shows how far such an error moves a
position at that SNR; a network trained with 1 % condition noise (``doublespot train --condition-noise
0.01``) learns positions that must hold over that spread of priors, so its error with the exact prior
cannot fall much below the MLE's with a 1 % error (docs/network.md).

    python scripts/prior_error_check.py [--data data/ds50k] [--snr-min 25] [--n 400]
        [--gammas 0.01 0.02] [--estimators mle,net] [--set net.checkpoint=PATH]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data/ds50k", help="data set folder (default data/ds50k)")
    parser.add_argument("--snr-min", type=float, default=25.0, help="spots above this peak SNR, dB (default 25)")
    parser.add_argument("--n", type=int, default=400, help="first N such test spots (default 400)")
    parser.add_argument("--gammas", type=float, nargs="+", default=[0.01, 0.02], help="relative prior errors")
    parser.add_argument("--estimators", default="mle,net", help="comma-separated names (default mle,net)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME.KEY=VALUE",
                        help="an estimator option, e.g. net.checkpoint=runs/net/best.pt (repeatable)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the perturbations (default 0)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    args = parser.parse_args(argv)
    if args.n < 1:
        parser.error(f"--n {args.n}: must be >= 1")
    if any(not 0.0 <= g < 1.0 for g in args.gammas):
        parser.error(f"--gammas {args.gammas}: each must be in [0, 1)")

    import numpy as np
    import torch

    import estimator
    from estimator.bound_eval import perturb_priors
    from estimator.evaluate.cli import parse_overrides
    from estimator.evaluate.conditions import dataset_config
    from estimator.evaluate.runner import bound_at_truth
    from simulator.dataset import load_split
    from simulator.dataset.generate import spot_model
    from simulator.dataset.model import Dataset

    torch.set_num_threads(args.threads)
    names = [n.strip() for n in args.estimators.split(",") if n.strip()]
    options = parse_overrides(args.set)
    raw = Dataset.open(args.data).manifest.config
    try:
        ests = {n: estimator.build(n, raw, **options.get(n, {})) for n in names}
    except (NotImplementedError, ValueError, FileNotFoundError) as error:
        parser.error(f"--estimators: {error}")
    data = load_split(args.data, "test")
    keep = np.nonzero(data["snr_db"] > args.snr_min)[0][:args.n]
    if keep.size == 0:
        parser.error(f"--snr-min {args.snr_min:g}: no test spot of {args.data} is brighter")
    data = {k: v[keep] for k, v in data.items()}
    n = keep.size
    phi = data.get("azimuth_rad", np.zeros(n))
    sigma = bound_at_truth(data, spot_model(dataset_config(raw)))
    crlb = float(np.sqrt((sigma ** 2).sum(axis=1).mean()))
    windows = data["windows"].astype(np.float64)
    print(f"{n} test spots of {args.data} above {args.snr_min:g} dB; CRLB {crlb:.4f} px; RMSE / CRLB:")
    gammas = [0.0, *args.gammas]
    print("| estimator | " + " | ".join("exact" if g == 0 else f"gamma={g:g}" for g in gammas) + " |")
    print("|---" * (len(gammas) + 1) + "|")
    for name, est in ests.items():
        rng = np.random.default_rng(args.seed)
        cells = []
        for g in gammas:
            prior = data["seidel"] if g == 0 else perturb_priors(data["seidel"], g, rng)
            result = est.estimate(windows, prior, np.zeros((n, 2)), azimuth_rad=phi)
            err = result.xy - data["truth_xy"]
            cells.append(f"{np.sqrt((err ** 2).sum(axis=1).mean()) / crlb:.3f}")
        print(f"| {name} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
