"""``doublespot evaluate``: accuracy versus time of every estimator against the Cramer-Rao bound.

Writes ``OUT/accuracy-vs-time.json``, ``OUT/accuracy-vs-time.md`` and the figures
``OUT/accuracy-vs-time-{pareto,kde,cdf,snr}.png`` (``docs/evaluation.md`` describes them).
"""
from __future__ import annotations

import argparse
import json
import shlex
from typing import Any

STEM = "accuracy-vs-time"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, help="data set folder (manifest.json + shards)")
    parser.add_argument("--split", default="test", choices=("train", "val", "test"), help="split (default test)")
    parser.add_argument("--quick", action="store_true",
                        help="seeded subset of --quick-n spots, 20 spots per aberration condition (CI)")
    parser.add_argument("--quick-n", type=int, default=300, help="spots in quick mode (default 300)")
    parser.add_argument("--estimators", default=None,
                        help="comma-separated names (default: every registered estimator)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="NAME.KEY=VALUE",
                        help="estimator option, e.g. net.checkpoint=runs/net/best.pt (VALUE parsed as JSON "
                             "when it is JSON, else a string); repeatable")
    parser.add_argument("--out", default="docs/benchmarks", help="output folder (default docs/benchmarks)")
    parser.add_argument("--threads", type=int, default=None, help="torch and Dr.Jit threads (default: theirs)")
    parser.add_argument("--seed", type=int, default=0, help="seed of subsets and prior perturbations (default 0)")
    parser.add_argument("--sensitivity-n", type=int, default=None,
                        help="spots of the prior-sensitivity subset (default 2000; quick: all)")
    parser.add_argument("--conditions-n", type=int, default=None,
                        help="spots per aberration condition (default 200; quick: 20; 0 skips)")
    parser.add_argument("--no-figures", action="store_true", help="write the JSON and Markdown only")


def parse_overrides(items: list[str], flag: str = "--set") -> dict[str, dict[str, Any]]:
    """``["net.checkpoint=a.pt", "mle.max_iter=60"]`` -> ``{"net": {"checkpoint": "a.pt"}, "mle": {"max_iter": 60}}``.

    ``flag`` names the command-line option in the error raised for a malformed item.
    """
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        key, sep, value = item.partition("=")
        name, dot, option = key.partition(".")
        if not (sep and dot and name and option):
            raise ValueError(f"{flag}: {item!r} must look like NAME.KEY=VALUE (e.g. net.checkpoint=best.pt)")
        try:
            parsed = json.loads(value)
        except json.JSONDecodeError:
            parsed = value
        out.setdefault(name, {})[option] = parsed
    return out


def canonical_command(args: argparse.Namespace) -> str:
    """The ``doublespot evaluate`` command line equivalent to ``args`` (recorded in the report)."""
    parts = ["doublespot", "evaluate", "--data", args.data, "--split", args.split]
    if args.quick:
        parts += ["--quick", "--quick-n", str(args.quick_n)]
    for flag, value in (("--estimators", args.estimators), ("--threads", args.threads),
                        ("--sensitivity-n", args.sensitivity_n), ("--conditions-n", args.conditions_n)):
        if value is not None:
            parts += [flag, str(value)]
    for item in args.overrides:
        parts += ["--set", item]
    parts += ["--seed", str(args.seed), "--out", args.out] + (["--no-figures"] if args.no_figures else [])
    return shlex.join(parts)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from estimator.evaluate.figures import write_figures
    from estimator.evaluate.report import write_json, write_markdown
    from estimator.evaluate.runner import EvaluationSettings, evaluate

    names = None if args.estimators is None else tuple(n.strip() for n in args.estimators.split(",") if n.strip())
    settings = EvaluationSettings(
        data_dir=args.data, split=args.split, quick=args.quick, quick_n=args.quick_n, estimators=names,
        options=parse_overrides(args.overrides), threads=args.threads, seed=args.seed,
        sensitivity_n=args.sensitivity_n if args.sensitivity_n is not None else (args.quick_n if args.quick else 2000),
        conditions_n=args.conditions_n if args.conditions_n is not None else (20 if args.quick else 200),
    )
    command = canonical_command(args)
    from simulator.errors import check_output_folder

    check_output_folder(args.out)  # an --out that cannot be a folder fails now, not after the evaluation
    result = evaluate(settings, command=command)
    figures = [] if args.no_figures else write_figures(result.report, result.errors, args.out, STEM,
                                                       np.random.default_rng(settings.seed))
    js = write_json(result.report, f"{args.out}/{STEM}.json")
    md = write_markdown(result.report, f"{args.out}/{STEM}.md", [str(f) for f in figures])
    print(f"wrote {js}, {md}" + "".join(f", {f}" for f in figures))
    if result.report["below_crlb"]:
        print(f"WARNING: {len(result.report['below_crlb'])} result(s) BELOW THE CRAMER-RAO BOUND: a bug to find; "
              f"see 'below_crlb' in {js}")
    return 0
