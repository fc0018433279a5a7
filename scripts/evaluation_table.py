#!/usr/bin/env python
"""The summary table of ``docs/evaluation.md`` ("Results on the 7,500-spot test split"), from the report.

Reads ``docs/benchmarks/accuracy-vs-time.json`` (written by ``doublespot evaluate``) and renders one row per
estimator, most to least error, then the bound's row. The table sits between the markers
``<!-- evaluation-table: begin -->`` and ``<!-- evaluation-table: end -->``; ``--write`` replaces what lies
between them, ``--check`` exits 1 when the page's table differs from the report's (a test runs it), and
without either the table is printed.

    python scripts/evaluation_table.py [--report docs/benchmarks/accuracy-vs-time.json]
        [--doc docs/evaluation.md] [--write | --check]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BEGIN = "<!-- evaluation-table: begin -->"
END = "<!-- evaluation-table: end -->"
HEADER = ("| estimator | RMSE px | RMSE x | RMSE y | RMSE / CRLB | median | p95 | spots/s batched | spots/s single "
          "| coverage |")


def table(report: dict) -> str:
    """The Markdown block of ``report`` (the evaluation's JSON): a line naming its command, wall time and
    machine, then the table: estimators by decreasing RMSE, then the bound (``crlb_px`` of the same spots, the
    same for every estimator of the report)."""
    rows = sorted(report["estimators"].items(), key=lambda kv: -kv[1]["rmse_px"])
    crlb = {round(r["crlb_px"], 6) for _, r in rows}
    if len(crlb) != 1:
        raise ValueError(f"estimators of the report were bounded on different spots (crlb_px {sorted(crlb)})")
    m = report["machine"]
    start, end = m.get("load_average_start", [float("nan")])[0], m.get("load_average", [float("nan")])[0]
    lines = [f"`{report['command']}`: {report['wall_seconds']:.0f} s wall on {m['cpu_model']}, {m['cores']} logical "
             f"cores, load average {start:.1f} at the start and {end:.1f} at the end.", "", HEADER, "|" + "---|" * 10]
    for name, r in rows:
        cov = r.get("coverage_1sigma")
        lines.append(f"| {name} | {r['rmse_px']:.3f} | {r['rmse_x_px']:.3f} | {r['rmse_y_px']:.3f} "
                     f"| {r['rmse_over_crlb']:.3g} | {r['median_err_px']:.3f} | {r['p95_err_px']:.3f} "
                     f"| {r['spots_per_s']:,.0f} | {r['spots_per_s_single']:,.0f} "
                     f"| {'' if cov is None else f'{cov:.3f}'} |")
    lines.append(f"| CRLB | {rows[0][1]['crlb_px']:.3f} | | | 1 | | | | | |")
    return "\n".join(lines)


def replace(page: str, new_table: str) -> str:
    """``page`` with the text between the markers replaced by ``new_table``."""
    if page.count(BEGIN) != 1 or page.count(END) != 1 or page.index(BEGIN) > page.index(END):
        raise ValueError(f"the page must hold one {BEGIN!r} line before one {END!r} line")
    head, rest = page.split(BEGIN)
    _, tail = rest.split(END)
    return f"{head}{BEGIN}\n{new_table}\n{END}{tail}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--report", type=Path, default=ROOT / "docs/benchmarks/accuracy-vs-time.json")
    parser.add_argument("--doc", type=Path, default=ROOT / "docs/evaluation.md")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--write", action="store_true", help="replace the table of --doc")
    mode.add_argument("--check", action="store_true", help="exit 1 when --doc's table is not the report's")
    args = parser.parse_args(argv)
    for path in (args.report, args.doc) if (args.write or args.check) else (args.report,):
        if not path.is_file():
            print(f"evaluation_table: {path} not found", file=sys.stderr)
            return 2
    try:
        new_table = table(json.loads(args.report.read_text()))
        if not (args.write or args.check):
            print(new_table)
            return 0
        page = args.doc.read_text()
        new_page = replace(page, new_table)
    except (ValueError, KeyError, json.JSONDecodeError) as err:
        print(f"evaluation_table: {err}", file=sys.stderr)
        return 2
    if args.check:
        if new_page != page:
            print(f"evaluation_table: the table of {args.doc} is not that of {args.report}; rerun with --write",
                  file=sys.stderr)
            return 1
        return 0
    if new_page != page:
        args.doc.write_text(new_page)
    print(f"evaluation_table: {args.doc} {'updated' if new_page != page else 'already current'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
