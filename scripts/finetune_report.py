"""The effect of fine-tuning on rendered frames, as a report: ``finetune-bench.{json,md}``.

    python scripts/finetune_report.py out/finetune [--out docs/benchmarks]

Reads what ``scripts/finetune_bench.sh`` leaves in its work folder: ``before/spacing.json`` (the shipped
network and the other estimators on the evaluation sequences), ``after/spacing.json`` (the fine-tuned
network on the same frames and priors), ``run/train_log.jsonl`` (the fine-tuning run) and
``dataset/manifest.json`` (the windows it was trained on). Writes, per sequence, the spacing SD, RMSE and
RMSE / bound of the network before and after, beside the other estimators of the "before" run, and the
fine-tuning run's validation RMSE before (the initial weights) and at its best epoch. Nothing is measured
here: every number comes from those files.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _records(log: Path) -> list[dict]:
    return [json.loads(line) for line in log.read_text().splitlines() if line.strip()]


def build(work: Path) -> dict:
    """The report dict from the work folder of ``scripts/finetune_bench.sh`` (module notes)."""
    paths = {k: work / k / "spacing.json" for k in ("before", "after")}
    for key, path in [*paths.items(), ("run", work / "run" / "train_log.jsonl"),
                      ("dataset", work / "dataset" / "manifest.json")]:
        if not path.is_file():
            raise FileNotFoundError(f"{key}: {path} is missing; run scripts/finetune_bench.sh first")
    before, after = (json.loads(p.read_text()) for p in paths.values())
    records = _records(work / "run" / "train_log.jsonl")
    start = next(r for r in records if r["event"] == "start")
    epochs = [r for r in records if r["event"] == "epoch"]
    end = next((r for r in reversed(records) if r["event"] == "end"), None)
    from simulator.dataset.model import Dataset

    manifest = Dataset.open(work / "dataset").manifest.to_dict()  # the one checked reader of a data set
    best = min(epochs, key=lambda r: r["val_rmse_px"]) if epochs else None
    sequences = {}
    for name, seq in after["bench"].items():
        b = before["bench"][name]
        if b["n_frames"] != seq["n_frames"] or b.get("priors") != seq.get("priors"):
            raise ValueError(f"{name}: before and after differ in frames or priors ({b['n_frames']} vs "
                             f"{seq['n_frames']}, {b.get('priors')} vs {seq.get('priors')})")
        keys = ("sd_px", "rmse_px", "bias_px", "rmse_over_bound")
        sequences[name] = {
            "n_frames": seq["n_frames"], "priors": seq["priors"], "bound_px": seq["bound_px"],
            "net_before": {k: b["estimators"]["net"][k] for k in keys},
            "net_after": {k: seq["estimators"]["net"][k] for k in keys},
            "others_before": {n: {k: e[k] for k in keys} for n, e in b["estimators"].items() if n != "net"},
        }
    return {
        "format": "doublespot-finetune-bench/1",
        "work": str(work),
        "commands": {"before": before["command"], "after": after["command"]},
        "machine": before.get("machine"),
        "dataset": {"n": manifest.get("n"), "split_sizes": manifest.get("split_sizes"),
                    "campaigns": [{k: c.get(k) for k in ("scene_name", "seed", "n_frames", "n_used")}
                                  for c in manifest.get("campaigns", [])]},
        "training": {"init_checkpoint": start.get("init_checkpoint"), "config": start.get("config"),
                     "init_val_rmse_px": start.get("init_val_rmse_px"),
                     "best_val_rmse_px": None if best is None else best["val_rmse_px"],
                     "best_epoch": None if best is None else best["epoch"] + 1,
                     "epochs_done": len(epochs), "wall_s": None if end is None else end["wall_s"],
                     "stop_reason": None if end is None else end["reason"], "device": start.get("device")},
        "sequences": sequences,
    }


def markdown(report: dict) -> str:
    t = report["training"]
    cfg = t["config"] or {}
    lines = [
        "# Fine-tuning the network on rendered bench frames",
        "",
        f"Made by `scripts/finetune_bench.sh` then `python scripts/finetune_report.py {report['work']}` "
        "(docs/finetune.md). Before: the shipped `estimator/net/checkpoints/net-paper.pt`; after: the fine-tuned "
        "`best.pt`, on the same evaluation frames with the same perturbed priors.",
        "",
        f"- Training windows: {report['dataset']['n']} ("
        + ", ".join(f"{k} {v}" for k, v in (report["dataset"]["split_sizes"] or {}).items()) + ") from "
        + ", ".join(f"{c['scene_name']} seed {c['seed']} ({c['n_used']} of {c['n_frames']} frames)"
                    for c in report["dataset"]["campaigns"]) + " (seeds other than the evaluation sequences').",
        f"- Fine-tuning: `--init {t['init_checkpoint']}`, lr {cfg.get('lr')}, warm-up {cfg.get('warmup_epochs')} "
        f"epochs, {cfg.get('epochs')} epochs planned, patience {cfg.get('patience')}; stopped ({t['stop_reason']}) "
        f"after {t['epochs_done']} epochs, {(t['wall_s'] or 0) / 60:.1f} min on {t['device']}.",
        f"- Validation RMSE per spot on the bench windows: {t['init_val_rmse_px']:.4f} px before (the shipped "
        f"weights), {t['best_val_rmse_px']:.4f} px at the best epoch ({t['best_epoch']}).",
        f"- Commands: `{report['commands']['before']}`; `{report['commands']['after']}`.",
        "",
        "## Spacing on the evaluation sequences",
        "",
        "Spacing SD and RMSE against the true per-frame spacing, px; RMSE / bound with the bound from the "
        "Cramer-Rao covariance of both spots.",
        "",
        "| sequence | frames | priors | bound | estimator | SD | RMSE | bias | RMSE/bound |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, seq in report["sequences"].items():
        rows = [("net (shipped)", seq["net_before"]), ("net (fine-tuned)", seq["net_after"]),
                *sorted(seq["others_before"].items())]
        for label, e in rows:
            ratio = e["rmse_over_bound"]
            lines.append(f"| {name} | {seq['n_frames']} | {seq['priors']} | {seq['bound_px']:.4f} | {label} "
                         f"| {e['sd_px']:.4f} | {e['rmse_px']:.4f} | {e['bias_px']:.4f} "
                         f"| {'-' if ratio is None else f'{ratio:.2f}'} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("work", help="work folder of scripts/finetune_bench.sh (default there: out/finetune)")
    parser.add_argument("--out", default="docs/benchmarks", help="output folder (default docs/benchmarks)")
    args = parser.parse_args(argv)
    from simulator.io.atomic import write_json_and_markdown

    try:
        report = build(Path(args.work))
    except (FileNotFoundError, ValueError, KeyError, StopIteration) as error:
        print(f"finetune_report: {error}", file=sys.stderr)
        return 2
    js, md = write_json_and_markdown(args.out, "finetune-bench", report, markdown(report))
    print(markdown(report))
    print(f"wrote {js}, {md}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
