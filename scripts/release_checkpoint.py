"""Copy a finished training run into the shipped checkpoint folder.

    python scripts/release_checkpoint.py runs/net estimator/net/checkpoints/net.pt --command "doublespot train ..."

writes the inference checkpoint (``best.pt`` without optimizer/scheduler/RNG states), the run's training
log and curves beside it (``net.train_log.jsonl``, ``net.curves.png``; with ``--previous-run`` also the
earlier stages' as ``net.stage1.*``, and with ``--previous-command`` their commands) and ``net.json``: the
command(s) that trained it, the command that made its data set (and, with ``--previous-data-command``, those
of earlier stages' data sets), the data set's manifest hash, the best epoch and its validation RMSE.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from estimator.net.checkpoint import release_checkpoint
from simulator.io.atomic import atomic_copy_file, atomic_write_json


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", help="training run folder (best.pt, train_log.jsonl, curves.png)")
    parser.add_argument("destination", help="checkpoint path to write, e.g. estimator/net/checkpoints/net.pt")
    parser.add_argument("--command", required=True, help="the command line that trained the run")
    parser.add_argument("--previous-run", action="append", default=[],
                        help="an earlier stage the run was initialised from (--init): its log and curves are "
                             "kept too, as NAME.stage1.*, NAME.stage2.*, ... (repeatable, in order)")
    parser.add_argument("--previous-command", action="append", default=[],
                        help="the command line of each --previous-run, in the same order (repeatable)")
    parser.add_argument("--data-command", default="scripts/dataset_summary.sh data/ds50k",
                        help="the command that made its data set")
    parser.add_argument("--previous-data-command", action="append", default=[],
                        help="the command that made an earlier stage's data set where it differs from "
                             "--data-command (repeatable; recorded as previous_data_commands)")
    args = parser.parse_args(argv)
    if args.previous_command and len(args.previous_command) != len(args.previous_run):
        parser.error(f"--previous-command: {len(args.previous_command)} given for {len(args.previous_run)} "
                     "--previous-run; give one per earlier stage, in order")
    run, dest = Path(args.run), Path(args.destination)
    dest.parent.mkdir(parents=True, exist_ok=True)
    state = release_checkpoint(run / "best.pt", dest)
    stem = dest.with_suffix("")
    stages = [(Path(p), f".stage{k + 1}") for k, p in enumerate(args.previous_run)] + [(run, "")]
    for folder, tag in stages:
        for name, suffix in (("train_log.jsonl", ".train_log.jsonl"), ("curves.png", ".curves.png")):
            if (folder / name).exists():
                atomic_copy_file(folder / name, str(stem) + tag + suffix)
    info = {
        "checkpoint": dest.name,
        "train_command": args.command,
        "previous_stages": [str(p) for p in args.previous_run],
        "previous_stage_commands": list(args.previous_command),
        "data_command": args.data_command,
        "previous_data_commands": list(args.previous_data_command),
        "manifest_hash": state["manifest_hash"],
        "best_epoch": state["best_epoch"],
        "best_val_rmse_px": state["best_val_rmse_px"],
        "epochs_at_best": state["epoch"] + 1,
        "wall_s_at_best": state["wall_s"],
        "torch_version": str(state["torch_version"]),
        "net_config": state["net_config"],
    }
    atomic_write_json(str(stem) + ".json", info, indent=2)
    print(json.dumps({k: info[k] for k in ("best_epoch", "best_val_rmse_px", "epochs_at_best")}))
    from estimator.net.calibration import calibration_path, load_calibration
    from simulator.errors import UsageError

    table = calibration_path(dest)
    if table.exists():
        try:
            load_calibration(table, dest)
        except UsageError:  # fitted for other bytes: the estimator refuses it until it is refit
            print(f"{table} was fitted for another checkpoint; refit it: python scripts/net_calibrate_sigma.py "
                  f"--checkpoint {dest} --overwrite (or pass sigma_calibration='off')")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
