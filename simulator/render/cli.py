"""``doublespot render SCENE --frames N --out DIR [--workers K] [--start I] [--set key=value ...]``.

Renders frames ``start .. start + N - 1`` of a scene as a resumable campaign (``docs/rendering.md``):
``DIR/frame_XXXXXX.exr`` and ``DIR/manifest.json``, with a progress bar on stderr.
"""
from __future__ import annotations

import argparse
import sys

_COMPRESSIONS = ("auto", "ZIP", "PIZ", "ZIPS", "RLE", "NONE")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scene", help="scene file (scenes/*.toml)")
    parser.add_argument("--frames", type=int, default=None, metavar="N",
                        help="number of frames (default: the scene's sequence.frames)")
    parser.add_argument("--out", required=True, metavar="DIR", help="campaign folder (created if needed)")
    parser.add_argument("--start", type=int, default=0, metavar="I", help="first frame index (default 0)")
    parser.add_argument("--workers", type=int, default=1, metavar="K",
                        help="processes of a local pool (default 1: render in this process)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scene field by its dotted name, validated like the file (repeatable)")
    parser.add_argument("--compression", default="auto", choices=_COMPRESSIONS,
                        help="lossless EXR compression; auto: PIZ with an ADC stage, else ZIP")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _count(name: str, value: int, low: int) -> None:
    if value < low:
        raise ValueError(f"{name}={value} must be an integer >= {low}")


def run(args: argparse.Namespace) -> int:
    from ..campaign import CampaignMismatchError, run_campaign
    from ..scene import SceneError, load_scene
    from .frame import FrameRenderer

    try:
        scene = load_scene(args.scene, args.overrides)
        frames = scene.sequence.frames if args.frames is None else args.frames
        _count("--frames", frames, 1)
        _count("--start", args.start, 0)
        _count("--workers", args.workers, 1)
        renderer = FrameRenderer(scene)
        compression = renderer.compression if args.compression == "auto" else args.compression
        summary = run_campaign(renderer, frames, args.out, start=args.start, workers=args.workers,
                               scene_hash=scene.scene_hash, seed=renderer.seed, progress=not args.quiet,
                               compression=compression)
    except (SceneError, CampaignMismatchError, ValueError, OSError) as error:
        print(f"doublespot render: {error}", file=sys.stderr)
        return 2
    print(f"{scene.scene.name}: {len(summary.rendered)} frames rendered ({len(summary.redone)} redone), "
          f"{len(summary.skipped) + len(summary.adopted)} already complete, in {summary.out_dir}")
    return 0
