"""``doublespot trace SCENE [--set key=value ...] [--json] [--xml PATH]``: trace the bench's spots."""
from __future__ import annotations

import argparse
import json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scene", help="scene file (scenes/*.toml)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scene field by its dotted name, validated like the file (repeatable)")
    parser.add_argument("--beam-tilt-urad", nargs=2, type=float, default=(0.0, 0.0), metavar=("X", "Y"),
                        help="tilt of the incoming beam in urad (moves both spots towards +x / +y)")
    parser.add_argument("--json", action="store_true", help="print JSON (floats at full float64 precision)")
    parser.add_argument("--xml", metavar="PATH", help="also write the wedge's Mitsuba scene as XML (+ PLY meshes)")


def run(args: argparse.Namespace) -> int:
    from ..scene import load_scene
    from . import trace, write_xml

    # Errors are reported by simulator.cli.main: one line, exit 2.
    scene = load_scene(args.scene, args.overrides)
    result = trace(scene, beam_tilt=(args.beam_tilt_urad[0] * 1e-6, args.beam_tilt_urad[1] * 1e-6))
    if args.xml:
        write_xml(scene, args.xml)
    out = {"scene": scene.scene.name, "scene_hash": scene.scene_hash, **result.to_dict()}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"{scene.scene.name}  glass index {result.glass_index!r}  ambient index {result.ambient_index!r}")
    print(f"{'path':<8} {'x_px':>20} {'y_px':>20} {'power':>12} {'h':>8} {'azimuth':>9}  seidel_rad")
    for s in result.spots:
        seidel = ", ".join(f"{v:+.4f}" for v in s.seidel_rad)
        print(f"{s.path:<8} {s.x_px!r:>20} {s.y_px!r:>20} {s.relative_power:12.6e} {s.field_height:8.5f} "
              f"{s.field_azimuth_rad:+9.5f}  [{seidel}]")
    print(f"spacing of front and rear spots: {result.spacing_px!r} px")
    return 0
