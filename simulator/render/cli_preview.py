"""``doublespot preview FRAME.exr --out PNG``: a log-stretched PNG of a frame with its spots marked."""
from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("frame", help="an OpenEXR frame written by `doublespot render`")
    parser.add_argument("--out", required=True, metavar="PNG", help="PNG file to write")
    parser.add_argument("--crop-px", type=int, default=40, help="side of the crop around each spot (px)")


def run(args: argparse.Namespace) -> int:
    from .preview import write_preview

    write_preview(args.frame, args.out, crop_px=args.crop_px)  # errors: one line, exit 2 (simulator.cli.main)
    print(f"wrote {args.out}")
    return 0
