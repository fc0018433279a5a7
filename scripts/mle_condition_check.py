"""The MLE against the bound on more spots of chosen aberration conditions than the report's 200.

    python scripts/mle_condition_check.py [--data data/ds50k] [--n 2000] [--seeds 1000 7]
                                          [--conditions "coma - astigmatism 2pi" "coma + astigmatism 2pi"]

For each condition and seed: ``n`` spots drawn by the rule of ``doublespot evaluate``'s condition table
(:func:`estimator.evaluate.conditions.render_conditions` over all 18 conditions, so a condition's spots do
not depend on which others are chosen; with the report's seed 1000 and n = 200 they are the report's
spots), the MLE with the exact prior, and RMSE / CRLB beside the per-spot statistic
``z = sqrt(mean((e / sigma)^2))`` over both axes, which the low-SNR spots dominate less; overall and split
at 20 dB. Prints a table; writes nothing.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data/ds50k", help="data set whose optics and noise to use")
    parser.add_argument("--n", type=int, default=2000, help="spots per condition and seed (default 2000)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1000, 7], help="draw seeds (default 1000 7)")
    parser.add_argument("--conditions", nargs="+", default=["coma - astigmatism 2pi", "coma + astigmatism 2pi"],
                        help="condition names of estimator.evaluate.conditions.CONDITIONS")
    args = parser.parse_args(argv)

    import estimator
    from estimator.evaluate import runner
    from estimator.evaluate.conditions import CONDITIONS, dataset_config, render_conditions
    from simulator.dataset.generate import spot_model

    known = {c.name: c for c in CONDITIONS}
    unknown = [c for c in args.conditions if c not in known]
    if unknown or args.n < 1:
        print(f"mle_condition_check: --conditions {unknown} unknown (known: {sorted(known)})" if unknown
              else f"mle_condition_check: --n={args.n} must be >= 1", file=sys.stderr)
        return 2
    from simulator.dataset.model import Dataset
    from simulator.errors import InputError

    try:
        raw = Dataset.open(args.data).manifest.config
    except InputError as error:
        print(f"mle_condition_check: --data: {error}", file=sys.stderr)
        return 2
    if not raw:
        print(f"mle_condition_check: --data: {args.data} has no generator config (use a `doublespot dataset` set)",
              file=sys.stderr)
        return 2
    cfg = dataset_config(raw)
    model = spot_model(cfg)
    mle = type(estimator.get("mle")).from_dataset_config(raw)  # as doublespot evaluate builds it
    chosen = set(args.conditions)
    print("| condition | seed | n | RMSE / CRLB | z (all) | z (<= 20 dB) | z (> 20 dB) | flagged |")
    print("|---|---|---|---|---|---|---|---|")
    for seed in args.seeds:
        for cond, data in zip(CONDITIONS, render_conditions(cfg, args.n, seed, CONDITIONS)):
            if cond.name not in chosen:
                continue
            sig = runner.bound_at_truth(data, model)
            res = mle.estimate(data["windows"], data["seidel"])
            err = res.xy - data["truth_xy"]
            ratio = np.sqrt(np.mean((err ** 2).sum(1))) / np.sqrt(np.mean((sig ** 2).sum(1)))
            hi = data["snr_db"] > 20.0
            z = [np.sqrt(np.mean((err[m] / sig[m]) ** 2)) for m in (slice(None), ~hi, hi)]
            print(f"| {cond.name} | {seed} | {args.n} | {ratio:.3f} | {z[0]:.3f} | {z[1]:.3f} | {z[2]:.3f} "
                  f"| {int(np.count_nonzero(res.flags))} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
