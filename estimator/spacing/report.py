"""The spacing report: JSON of every sequence and estimator, a text table, and the paper's numbers kept
apart and labelled as the paper's."""
from __future__ import annotations

import datetime
import math
from pathlib import Path
from typing import Any

from estimator.spacing.sequence import SequenceResult
from simulator.io.atomic import atomic_write_json

__all__ = ["PAPER_REFERENCE", "SCHEMA", "sequence_dict", "table", "write_json"]

SCHEMA = "doublespot.spacing/1"

PAPER_REFERENCE: dict[str, Any] = {
    "note": "numbers reported by the paper (its Sections 3.2 and 4), for reference; not measured here",
    "simulated_spacing_rmse_px": {"cog": 0.3361, "gfit": 0.1284, "net": 0.0562},
    "simulated_spacing_sd_px": {"net": 0.0213},
    "bench_measured_spacing_sd_px": {"min": 0.015, "max": 0.039},
}


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def sequence_dict(result: SequenceResult, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """JSON-ready summary of one sequence: per estimator ``sd_px``, ``rmse_px``, ``n_frames``, ``priors``,
    ``bound_px`` (where computable), ``rmse_over_bound`` and the 2-D distance's statistics."""
    estimators: dict[str, Any] = {}
    for name, run in result.runs.items():
        s = run.stats
        entry = {**s.to_dict(), "priors": result.priors, "bound_px": _num(result.bound_px),
                 "rmse_over_bound": _num(s.rmse_px / result.bound_px) if result.bound_px else None,
                 "distance": {"sd_px": run.distance_stats.sd_px, "rmse_px": run.distance_stats.rmse_px,
                              "bias_px": run.distance_stats.bias_px},
                 "flagged_windows": run.flagged, "seconds_per_spot": run.seconds_per_spot,
                 "prior_frame": "field frame + azimuth_rad" if run.took_azimuth else "window frame (five coefficients)",
                 "snapped_azimuth_rad": run.snapped_azimuth_rad}
        estimators[name] = entry
    return {
        "name": result.name,
        "priors": result.priors,
        "n_frames": int(result.truth.shape[0]),
        "true_spacing_mean_px": float(result.true_distance.mean()),
        "true_spacing_range_px": [float(result.true_distance.min()), float(result.true_distance.max())],
        "bound_px": _num(result.bound_px),
        "estimators": estimators,
        "skipped": dict(result.skipped),
        **(extra or {}),
    }


def table(seq: dict[str, Any]) -> str:
    """Plain-text table of one sequence dict (``sequence_dict``)."""
    head = f"{seq['name']}  ({seq['n_frames']} frames, priors {seq['priors']}, bound {seq['bound_px'] or float('nan'):.4f} px)"
    lines = [head, f"  {'estimator':<12}{'SD px':>10}{'RMSE px':>10}{'bias px':>10}{'RMSE/bound':>12}"]
    for name, e in sorted(seq["estimators"].items(), key=lambda kv: kv[1]["rmse_px"]):
        ratio = e["rmse_over_bound"]
        lines.append(f"  {name:<12}{e['sd_px']:>10.4f}{e['rmse_px']:>10.4f}{e['bias_px']:>10.4f}"
                     f"{(f'{ratio:.2f}' if ratio is not None else '-'):>12}")
    for name, why in seq["skipped"].items():
        lines.append(f"  {name:<12}skipped: {why.splitlines()[0][:100]}")
    return "\n".join(lines)


def write_json(path: str | Path, command: str, machine: dict[str, Any], seed: int,
               simulated: dict[str, Any] | None, bench: dict[str, Any] | None,
               estimator_options: dict[str, dict[str, Any]] | None = None) -> dict[str, Any]:
    """Write the report (``simulated`` and/or ``bench`` sections) atomically and return it.

    ``estimator_options`` (``--option``, e.g. another network checkpoint) is recorded as given; ``{}``
    means every estimator ran with its defaults (the shipped checkpoints).
    """
    report = {
        "schema": SCHEMA,
        "date_utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "command": command,
        "seed": seed,
        "machine": machine,
        "estimator_options": dict(estimator_options or {}),
        "paper_reference": PAPER_REFERENCE,
        "simulated": simulated,
        "bench": bench,
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, report, indent=2)
    return report
