#!/usr/bin/env python
"""Accuracy at four field azimuths: the same spots' distribution rendered at 0, pi/4, pi/2 and 2 rad.

For each azimuth a data set of the paper's distribution (Seidel uniform in +-4 pi, SNR 5-30 dB, 2 e-
background, 3 e- read noise, p = 1.5, w0/R = 0.4, 32 x 32) is generated with one fixed field azimuth
(``doublespot dataset --azimuth RAD``; the priors stay in the field frame and the estimators receive the
azimuth), and its test split is evaluated exactly as ``doublespot evaluate`` does (the bound at the truth,
exact priors): RMSE / CRLB overall and per 5-dB bin, and the coverage of each estimator's own one-sigma.
The same seed at every azimuth gives the same Seidel vectors, positions and SNRs, so the four rows differ
by the azimuth alone.

    python scripts/bench_azimuth.py [--n 10000] [--seed 11] [--estimators net,mle,atcog]
        [--work data/azimuth] [--out docs/benchmarks]

Writes ``OUT/azimuth.json`` and ``OUT/azimuth.md``; the data sets stay in ``--work`` (regenerated in
place when they already hold the same set).
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

AZIMUTHS = (("0", 0.0), ("pi/4", math.pi / 4), ("pi/2", math.pi / 2), ("2 rad", 2.0))


def _row(report: dict, name: str) -> dict:
    r = report["estimators"][name]
    return {"n": r["n"], "rmse_px": r["rmse_px"], "crlb_px": r["crlb_px"], "rmse_over_crlb": r["rmse_over_crlb"],
            "rmse_over_crlb_ci95": r.get("rmse_over_crlb_ci95"), "coverage_1sigma": r.get("coverage_1sigma"),
            "by_snr_bin": [{"snr_db_lo": b["snr_db_lo"], "snr_db_hi": b["snr_db_hi"], "n": b["n"],
                            "rmse_over_crlb": b["rmse_over_crlb"], "coverage_1sigma": b.get("coverage_1sigma")}
                           for b in r["by_snr_bin"]]}


def markdown(result: dict) -> str:
    m = result["machine"]
    lines = ["# Accuracy at four field azimuths", "",
             f"Regenerate with `{result['command']}`. Machine: {m['cpu']}, {m['logical_cores']} cores, load average "
             f"{m['load_average_1_5_15']} at the start; {result['wall_s']:.0f} s.", "",
             f"Each row: the test split ({result['rows'][0]['results'][result['estimators'][0]]['n']} spots) of a "
             f"{result['n']}-spot data set of the paper's distribution (seed {result['seed']}) rendered at one field "
             "azimuth; exact priors in the field frame, the azimuth passed to every estimator; the bound at the "
             "truth. RMSE / CRLB overall (with its 95 % bootstrap interval over the spots, "
             "`estimator.evaluate.metrics.ratio_interval`), then per 5-dB bin; coverage of the estimator's own "
             "one-sigma per axis (target 0.683).", ""]
    bins = result["rows"][0]["results"][result["estimators"][0]]["by_snr_bin"]
    head = ["azimuth", "estimator", "RMSE (px)", "RMSE/CRLB", "95 % interval"] + [f"{b['snr_db_lo']:g}-{b['snr_db_hi']:g} dB"
                                                                    for b in bins] + ["coverage"]
    lines += ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for row in result["rows"]:
        for name in result["estimators"]:
            r = row["results"].get(name)
            if r is None:
                lines.append(f"| {row['azimuth']} | {name} | skipped: {row['skipped'].get(name, '')} |")
                continue
            cov = "-" if r["coverage_1sigma"] is None else f"{r['coverage_1sigma']:.3f}"
            ci = r.get("rmse_over_crlb_ci95")
            ci_text = "-" if ci is None else f"{ci[0]:.2f}-{ci[1]:.2f}"
            cells = [row["azimuth"], name, f"{r['rmse_px']:.4f}", f"{r['rmse_over_crlb']:.3f}", ci_text]
            lines.append("| " + " | ".join(cells + [f"{b['rmse_over_crlb']:.2f}" for b in r["by_snr_bin"]] + [cov]) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10_000, help="spots per data set (test split: 15 %%; default 10000)")
    parser.add_argument("--seed", type=int, default=11, help="seed of the four data sets (default 11)")
    parser.add_argument("--estimators", default="net,mle,atcog", help="comma-separated (default net,mle,atcog)")
    parser.add_argument("--threads", type=int, default=None, help="torch and Dr.Jit threads (default: theirs)")
    parser.add_argument("--work", default="data/azimuth", help="folder of the data sets (default data/azimuth)")
    parser.add_argument("--out", default="docs/benchmarks", help="output folder (default docs/benchmarks)")
    args = parser.parse_args(argv)
    names = tuple(n.strip() for n in args.estimators.split(",") if n.strip())
    if args.n < 100:
        parser.error(f"--n {args.n}: must be >= 100 (the test split is 15 % of it)")

    import estimator
    from benchmarks.harness import machine_record, write_report
    from estimator.evaluate.runner import EvaluationSettings, evaluate
    from simulator.dataset.config import DatasetConfig
    from simulator.dataset.generate import generate

    unknown = [n for n in names if n not in estimator.names()]
    if unknown:
        parser.error(f"--estimators: {unknown} not registered; choose from {sorted(estimator.names())}")
    command = "python scripts/bench_azimuth.py" + "".join(f" {a}" for a in (argv if argv is not None else sys.argv[1:]))
    machine, start = machine_record(libraries=("torch", "drjit")), time.perf_counter()
    rows = []
    for k, (label, phi) in enumerate(AZIMUTHS):
        folder = Path(args.work) / f"az{k}"
        folder.parent.mkdir(parents=True, exist_ok=True)
        generate(DatasetConfig(n=args.n, seed=args.seed, azimuth_rad=phi), folder, progress=False)
        settings = EvaluationSettings(data_dir=str(folder), split="test", estimators=names, threads=args.threads,
                                      seed=0, sensitivity_n=1, conditions_n=0)
        report = evaluate(settings, command=command).report
        results = {n: _row(report, n) for n in names if n in report["estimators"]}
        rows.append({"azimuth": label, "azimuth_rad": phi, "results": results, "skipped": report.get("skipped", {}),
                     "below_crlb": report.get("below_crlb", [])})
        print(f"azimuth {label}: " + ", ".join(f"{n} {r['rmse_over_crlb']:.3f}" for n, r in results.items()), flush=True)
    result = {"format": "doublespot-azimuth/1", "command": command, "n": args.n, "seed": args.seed,
              "estimators": list(names), "machine": machine, "rows": rows, "wall_s": time.perf_counter() - start}
    paths = write_report(args.out, "azimuth", result, markdown(result))
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


if __name__ == "__main__":
    sys.exit(main())
