#!/usr/bin/env python
"""Maximum-likelihood fit against the Cramer-Rao bound on a data-set split, per SNR bin.

Writes ``docs/benchmarks/mle-vs-crlb.json`` and ``.md`` (``estimator.bound_eval``). Usage::

    doublespot dataset --n 10000 --seed 0 --out /tmp/ds10k --no-progress   # a 1,500-spot test split
    python scripts/bench_mle_vs_crlb.py --data /tmp/ds10k --split test
    python scripts/bench_mle_vs_crlb.py --data /tmp/ds10k --quick          # first 300 spots
    doublespot dataset --n 50000 --seed 0 --out /tmp/ds50k --no-progress   # the 7,500-spot test split
    python scripts/bench_mle_vs_crlb.py --data /tmp/ds50k --gammas --no-zero-prior \
        --out docs/benchmarks/mle-vs-crlb-7500                              # exact prior only

The perturbed priors draw from ``numpy.random.default_rng(--seed)``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="data set directory (manifest.json and shards)")
    parser.add_argument("--split", default="test", choices=("train", "val", "test"))
    parser.add_argument("--quick", action="store_true", help="only the first 300 spots of the split")
    parser.add_argument("--n-max", type=int, default=None, help="only the first N spots (overrides --quick)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the prior perturbations")
    parser.add_argument("--gammas", type=float, nargs="*", default=[0.05, 0.1, 0.2],
                        help="relative prior perturbations (none: exact prior only)")
    parser.add_argument("--no-zero-prior", action="store_true", help="skip the run with the prior set to zero")
    parser.add_argument("--out", default=str(ROOT / "docs" / "benchmarks" / "mle-vs-crlb"),
                        help="output stem: writes STEM.json and STEM.md")
    args = parser.parse_args(argv)

    import numpy as np

    from estimator.bound_eval import evaluate_mle_vs_crlb, format_markdown, write_report

    n_max = args.n_max if args.n_max is not None else (300 if args.quick else None)
    report = evaluate_mle_vs_crlb(args.data, args.split, n_max=n_max, gammas=tuple(args.gammas),
                                  rng=np.random.default_rng(args.seed), zero_prior=not args.no_zero_prior)
    report["perturbation_seed"] = args.seed
    js, md = write_report(report, args.out)
    print(format_markdown(report))
    print(f"wrote {js} and {md}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
