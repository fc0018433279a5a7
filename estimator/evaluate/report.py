"""Writing the accuracy-versus-time report: ``accuracy-vs-time.json`` and its Markdown tables.

The Markdown holds, in this order: the run (data, machine, threads, command); loud warnings for any
result below the Cramer-Rao bound; the overall table; the Pareto front; the per-SNR-bin table; each
RMSE / CRLB with its bootstrap interval; the prior sensitivity; the 18 aberration conditions; the
condition-token ablation (``net`` against ``net-notoken``, when both ran); the skipped estimators; and,
apart and labelled as such, the numbers the paper reports (:data:`PAPER_REFERENCE`), which this project
does not reproduce here.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from simulator.io.atomic import atomic_write_json, atomic_write_text

from .metrics import BOOTSTRAP_RESAMPLES

__all__ = ["PAPER_REFERENCE", "write_json", "format_markdown", "write_markdown"]

PAPER_REFERENCE: tuple[tuple[str, str, str], ...] = (
    ("network RMSE over the 18 composite aberration conditions and noise levels", "0.011 - 0.021 px",
     "Abstract; Section 3.1 (Figure 3(3)); Conclusions"),
    ("network RMSE with a 10 % prior perturbation (gamma = 0.10, eq. 8)", "0.032 px (from 0.021 px)",
     "Section 3.1, prior sensitivity"),
    ("network RMSE with the Seidel prior forced to zero (uninformed ablation)", "0.152 px",
     "Section 3.1, prior sensitivity"),
)
"""``(quantity, value, where in the paper)``: the paper's headline simulation numbers, quoted verbatim
from ``aberration-conditioned-centroiding`` (the paper), not results of this project."""


def write_json(report: dict, path: str | os.PathLike) -> Path:
    """Write ``report`` as indented JSON, atomically (:mod:`simulator.io.atomic`); NaN and inf are not valid
    JSON: the report holds ``null``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write_json(path, report, indent=2, allow_nan=False)


def _f(value: Any, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}f}"


def _rate(value: Any) -> str:
    if value is None:
        return "-"
    return f"{value:,.0f}" if value >= 10 else f"{value:.2f}"


def _overall_table(report: dict) -> list[str]:
    rows = ["| estimator | RMSE | RMSE x | RMSE y | RMSE/CRLB | median | p95 | bias x | bias y | spots/s batched "
            "| us/spot | spots/s single | flagged |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in report["estimators"].items():
        rows.append(
            f"| {name} | {_f(r['rmse_px'])} | {_f(r['rmse_x_px'])} | {_f(r['rmse_y_px'])} | {_f(r['rmse_over_crlb'], 3)} "
            f"| {_f(r['median_err_px'])} | {_f(r['p95_err_px'])} | {_f(r['bias_x_px'])} | {_f(r['bias_y_px'])} "
            f"| {_rate(r['spots_per_s'])} | {_f(r['us_per_spot'], 1)} | {_rate(r['spots_per_s_single'])} "
            f"| {r['flags']['any']} |")
    bound = next(iter(report["estimators"].values()), None)
    if bound is not None:
        rows.append(f"| *CRLB* | {_f(bound['crlb_px'])} | | | 1 | | | | | | | | |")
    return rows


def _bin_table(report: dict) -> list[str]:
    names = list(report["estimators"])
    if not names:
        return []
    bins = report["estimators"][names[0]]["by_snr_bin"]
    head = "| SNR dB | n | CRLB | " + " | ".join(f"{n} RMSE (/CRLB)" for n in names) + " |"
    rows = [head, "|" + "---|" * (3 + len(names))]
    for k, b in enumerate(bins):
        cells = []
        for name in names:
            r = report["estimators"][name]["by_snr_bin"][k]
            cells.append(f"{_f(r['rmse_px'])} ({_f(r['rmse_over_crlb'], 2)})")
        rows.append(f"| {b['snr_db_lo']:g}-{b['snr_db_hi']:g} | {b['n']} | {_f(b['crlb_px'])} | " + " | ".join(cells) + " |")
    return rows


def _interval(r: dict) -> str:
    ci = r.get("rmse_over_crlb_ci95")
    ratio = _f(r["rmse_over_crlb"], 2)
    return ratio if ci is None else f"{ratio} ({ci[0]:.2f}-{ci[1]:.2f})"


def _interval_table(report: dict) -> list[str]:
    """RMSE / CRLB of every estimator, overall and per bin, with its 95 % bootstrap interval."""
    names = list(report["estimators"])
    if not names:
        return []
    bins = report["estimators"][names[0]]["by_snr_bin"]
    rows = [f"RMSE / CRLB (95 % percentile-bootstrap interval over the spots, {BOOTSTRAP_RESAMPLES:,} resamples: "
            "how far the ratio itself could move on another draw of the same number of spots; a few large misses widen it).", "",
            "| estimator | overall | " + " | ".join(f"{b['snr_db_lo']:g}-{b['snr_db_hi']:g} dB" for b in bins) + " |",
            "|" + "---|" * (2 + len(bins))]
    for name in names:
        r = report["estimators"][name]
        rows.append(f"| {name} | {_interval(r)} | " + " | ".join(_interval(b) for b in r["by_snr_bin"]) + " |")
    return rows


def _sensitivity_table(report: dict) -> list[str]:
    sens = report.get("prior_sensitivity", {})
    ests = sens.get("estimators", {})
    if not ests:
        return [sens.get("note", "No estimator that uses priors was run.")]
    labels = list(next(iter(ests.values())))
    rows = [f"{sens['n']} spots (seeded subset), perturbation {sens['perturbation']}; bound {sens['bound']}. "
            "RMSE in px (RMSE / CRLB).", "",
            "| estimator | " + " | ".join(labels) + " |", "|" + "---|" * (1 + len(labels))]
    for name, by_label in ests.items():
        rows.append(f"| {name} | " + " | ".join(
            f"{_f(by_label[k]['rmse_px'])} ({_f(by_label[k]['rmse_over_crlb'], 2)})" for k in labels) + " |")
    return rows


def _conditions_table(report: dict) -> list[str]:
    cond = report.get("conditions", {}).get("conditions", [])
    if not cond:
        return ["Not run."]
    names = list(cond[0]["estimators"])
    c = report["conditions"]
    rows = [f"{c['n_per_condition']} noisy spots per condition, peak SNR uniform over "
            f"{c['snr_db_range'][0]:g}-{c['snr_db_range'][1]:g} dB, truth uniform within the data set's translation "
            f"range, seed {c['seed']}; prior = the condition's exact Seidel vector. RMSE in px (RMSE / CRLB).", "",
            "| condition | S1..S5 (rad) | CRLB | " + " | ".join(names) + " |", "|" + "---|" * (3 + len(names))]
    for row in cond:
        s = ", ".join(f"{v:.2f}" for v in row["seidel_rad"])
        rows.append(f"| {row['name']} | {s} | {_f(row['crlb_px'])} | " + " | ".join(
            f"{_f(row['estimators'][n]['rmse_px'])} ({_f(row['estimators'][n]['rmse_over_crlb'], 2)})"
            for n in names) + " |")
    return rows


def _ablation_table(report: dict) -> list[str]:
    abl = report.get("ablation")
    if not abl:
        return []
    with_token, without = abl["estimators"]
    robust = with_token == "net"
    what = ("the robust design without its condition token (the six window-frame aberration components); both "
            "take the tilt's exact shift from the prior's S5 and the level and start features"
            if robust else "the same architecture without the condition token")
    rows = [f"`{with_token}` (conditioned on the exact Seidel prior) against `{without}`, {what}, on the same "
            "spots (how each checkpoint was trained, and on which data: docs/network.md). RMSE in px (RMSE / CRLB); "
            "the last column is the RMSE without the token over the RMSE with it.", "",
            f"| SNR dB | n | CRLB | {with_token} | {without} | ratio |", "|---|---|---|---|---|---|"]
    for b in [*abl["by_snr_bin"], {**abl["overall"], "snr_db_lo": None}]:
        where = "all" if b["snr_db_lo"] is None else f"{b['snr_db_lo']:g}-{b['snr_db_hi']:g}"
        x, y = b[with_token], b[without]
        rows.append(f"| {where} | {b['n']} | {_f(b['crlb_px'])} | {_f(x['rmse_px'])} ({_f(x['rmse_over_crlb'], 2)}) "
                    f"| {_f(y['rmse_px'])} ({_f(y['rmse_over_crlb'], 2)}) "
                    f"| {_f(b['rmse_ratio_without_over_with'], 2)} |")
    sub = abl.get("subset")
    if sub:
        cells = [(k, v) for k, v in sub.items() if k != "n"]
        rows += ["", f"On the {sub['n']}-spot prior-sensitivity subset: " + "; ".join(
            f"{k} {_f(v['rmse_px'])} px ({_f(v['rmse_over_crlb'], 2)})" for k, v in cells) + "."]
    return rows


def format_markdown(report: dict, figures: list[str] | None = None) -> str:
    """The Markdown report of :func:`estimator.evaluate.runner.evaluate`'s ``report``."""
    d, m = report["data"], report["machine"]
    load = m.get("load_average_start")
    lines = [
        "# Accuracy versus time of the spot estimators",
        "",
        f"Data: `{d['dir']}`, split `{d['split']}`, {d['n']} of {d['n_split']} spots"
        f"{' (quick mode: seeded subset)' if d['quick'] else ''}; manifest sha256 `{d['manifest_sha256'][:16]}...`.",
        f"Priors: {report['priors']}. Bound: {report['bound']}.",
        f"Machine: {m['cpu_model']}, {m['cores']} logical cores, torch threads {m.get('torch_threads')}, "
        f"Dr.Jit threads {m.get('drjit_threads')}, load average {load} at the start and {m.get('load_average')} "
        f"at the end (a shared machine: throughput is indicative). Threads requested: {report['threads']}.",
        f"Command: `{report['command']}`",
        "",
    ]
    if report["below_crlb"]:
        lines += ["## WARNING: results below the Cramer-Rao bound", "",
                  "An RMSE significantly below the bound is a bug (truth leaking into an estimate, a bound for other "
                  "optics or noise, a wrong reference), never a result:", ""]
        for b in report["below_crlb"]:
            lines.append(f"- {b['where']}, SNR {b['snr_db_lo']}..{b['snr_db_hi']} dB: RMSE/CRLB "
                         f"{b['rmse_over_crlb']:.3f} < {b['threshold']:.3f} (n = {b['n']})")
        lines.append("")
    lines += [
        "## Overall",
        "",
        "Errors `estimate - truth` in px over every spot (flagged ones included); RMSE = sqrt(mean(dx^2 + dy^2)); "
        "median and p95 of the distance error; spots/s batched after a warm-up, and one spot per call.",
        "",
        *_overall_table(report),
        "",
        "## Pareto front of error against time",
        "",
        "Estimators no other one beats on both RMSE and time per spot (fastest first): "
        + (", ".join(f"`{n}`" for n in report["pareto_front"]) or "none") + ".",
        "",
        "## Per SNR bin",
        "",
        *_bin_table(report),
        "",
        "## How certain each ratio is",
        "",
        *_interval_table(report),
        "",
        "## Prior sensitivity",
        "",
        *_sensitivity_table(report),
        "",
        "## The 18 composite aberration conditions",
        "",
        *_conditions_table(report),
        "",
    ]
    if report.get("ablation"):
        lines += ["## The condition token (ablation)", "", *_ablation_table(report), ""]
    if report["skipped"]:
        lines += ["## Skipped estimators", ""]
        lines += [f"- `{n}`: {why}" for n, why in report["skipped"].items()]
        lines.append("")
    lines += [
        "## Reported by the paper, not reproduced here",
        "",
        "The paper's own headline simulation numbers, for reference only (its data, optics and noise differ "
        "from this project's; none of these numbers was measured by this project):",
        "",
        "| quantity (paper) | value (paper) | where |",
        "|---|---|---|",
        *[f"| {q} | {v} | {w} |" for q, v, w in PAPER_REFERENCE],
        "",
    ]
    if figures:
        lines += ["## Figures", ""] + [f"![{Path(f).stem}]({Path(f).name})" for f in figures] + [""]
    return "\n".join(lines)


def write_markdown(report: dict, path: str | os.PathLike, figures: list[str] | None = None) -> Path:
    """Write :func:`format_markdown` to ``path`` (atomically)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write_text(path, format_markdown(report, figures))
