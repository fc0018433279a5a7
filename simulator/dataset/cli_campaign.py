"""``doublespot dataset-from-campaign CAMPAIGN_DIR... --out DIR``: a training set from rendered frames.

Cuts the front and rear windows of every frame of the campaigns (detected positions, photo-electrons),
labels them from the frames' truth and writes the synthetic data set's shard layout, split by frame
(:mod:`simulator.dataset.from_campaign`, ``docs/finetune.md``).
"""
from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("campaigns", nargs="+", metavar="CAMPAIGN_DIR", help="campaign folders (doublespot render)")
    p.add_argument("--out", required=True, help="output folder (shards, manifest.json, summary.json)")
    p.add_argument("--val-fraction", type=float, default=0.15, help="share of frames in val (default 0.15)")
    p.add_argument("--test-fraction", type=float, default=0.15,
                   help="share of frames in test (default 0.15; 0 writes no test split)")
    p.add_argument("--seed", type=int, default=0, help="seed of the frame split and the condition error")
    p.add_argument("--relative-error", type=float, default=0.0,
                   help="relative error per coefficient of the stored Seidel condition (default 0: the truth)")
    p.add_argument("--centres", choices=("detected", "truth"), default="detected",
                   help="cut windows around the detected positions (default, as deployed) or the truth")
    p.add_argument("--scene", action="append", default=[], metavar="PATH",
                   help="scene file: once for every campaign or once per campaign in order "
                        "(default: scenes/<scene_name>.toml of each campaign's frames)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override the campaigns were rendered with (repeatable; sequence.seed comes from the campaign)")
    p.add_argument("--scenes-dir", default="scenes", help="folder of the scene files (default scenes)")
    p.add_argument("--shard-size", type=int, default=5_000, help="samples per shard file (default 5000)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--skip-bad-frames", action="store_true",
                   help="leave out (and count) frames that are missing or differ from the sha256 their campaign "
                        "manifest records, instead of stopping with an error")
    p.add_argument("--overwrite", action="store_true",
                   help="--out holds another data set: delete its shards, manifest and summary first")


def run(args: argparse.Namespace) -> int:
    from ..errors import UsageError
    from .from_campaign import ConversionConfig, convert_campaigns, open_campaign

    n = len(args.campaigns)
    if len(args.scene) not in (0, 1, n):
        raise UsageError(f"--scene given {len(args.scene)} times: give it once, or once per campaign ({n})")
    scenes = args.scene * n if len(args.scene) == 1 else (args.scene or [None] * n)
    config = ConversionConfig(val_fraction=args.val_fraction, test_fraction=args.test_fraction, seed=args.seed,
                              relative_error=args.relative_error, centres=args.centres,
                              shard_size=args.shard_size)
    campaigns = [open_campaign(folder, scene, args.overrides, args.scenes_dir)
                 for folder, scene in zip(args.campaigns, scenes)]
    manifest = convert_campaigns(campaigns, args.out, config, progress=not args.no_progress,
                                 overwrite=args.overwrite, skip_bad_frames=args.skip_bad_frames)
    sizes, frames = manifest["split_sizes"], manifest["split_frames"]
    bad = sum(str(item.get("reason", "")).startswith("bad frame") for item in manifest["skipped"])
    skipped = f"{len(manifest['skipped'])} skipped" + (f", {bad} of them bad frames" if bad else "")
    print(f"{manifest['n']} windows from {sum(frames.values())} frames of {len(campaigns)} campaign(s) "
          f"({skipped}): " + ", ".join(f"{s} {sizes[s]} ({frames[s]} frames)" for s in sizes))
    print(f"wrote {args.out}/manifest.json and summary.json")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="doublespot dataset-from-campaign")
    add_arguments(parser)
    return run(parser.parse_args(argv))
