"""``doublespot preview FRAME.exr --out PNG``: a log-stretched PNG of a frame with its spots marked."""
from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("frame", help="an OpenEXR frame written by `doublespot render`")
    parser.add_argument("--out", required=True, metavar="PNG", help="PNG file to write")
    parser.add_argument("--crop-px", type=int, default=40, help="side of the crop around each spot (px)")


def run(args: argparse.Namespace) -> int:
    from ..io import FrameFormatError
    from .preview import write_preview

    try:
        write_preview(args.frame, args.out, crop_px=args.crop_px)
    except (FrameFormatError, ValueError, OSError) as error:
        print(f"doublespot preview: {error}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}")
    return 0
