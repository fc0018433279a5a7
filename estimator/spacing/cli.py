"""``doublespot spacing [SCENE_OR_DIR ...] [--simulated] [--quick] [--frames N] [--exact-priors] [--out DIR]``.

Spacing invariance (``docs/spacing.md``): the simulated double-spot test and/or the rendered bench, every
available estimator, ``DIR/spacing.json`` and ``DIR/spacing-*.png``. A scene file is rendered (or resumed)
into ``--work/<scene name>`` first; a campaign folder is analysed as it is. With neither a scene nor
``--simulated`` both bench scenes and the simulated test run.
"""
from __future__ import annotations

import argparse
import shlex
import sys

DEFAULT_SCENES = ("scenes/wedge-49px.toml", "scenes/wedge-115px.toml")
QUICK_BENCH_FRAMES = 40
QUICK_SIM_FRAMES = 50
FULL_SIM_FRAMES = 200


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("targets", nargs="*", metavar="SCENE_OR_DIR",
                        help="scene files (rendered into --work) or campaign folders (default: both bench scenes "
                             "and the simulated test)")
    parser.add_argument("--simulated", action="store_true", help="run the simulated double-spot test")
    parser.add_argument("--quick", action="store_true",
                        help=f"short run: {QUICK_BENCH_FRAMES} bench frames, {QUICK_SIM_FRAMES} simulated frames")
    parser.add_argument("--frames", type=int, default=None, metavar="N",
                        help="bench frames per sequence (default: the scene's sequence.frames, or all frames of "
                             "a folder; --quick: 40)")
    parser.add_argument("--sim-frames", type=int, default=None, metavar="N",
                        help=f"simulated frames (default {FULL_SIM_FRAMES}; --quick: {QUICK_SIM_FRAMES})")
    parser.add_argument("--snr-db", type=float, nargs="+", default=[10.0, 20.0, 30.0], metavar="DB",
                        help="peak SNRs of the simulated test (default 10 20 30; figures at 20 when present)")
    parser.add_argument("--spacing-px", type=float, default=49.0, help="simulated spacing, px (default 49)")
    parser.add_argument("--displacement", choices=("uniform", "gaussian"), default="uniform",
                        help="common per-frame displacement of the simulated pair (default uniform)")
    parser.add_argument("--displacement-px", type=float, default=2.0,
                        help="its half-width (uniform) or sigma (gaussian), px (default 2)")
    parser.add_argument("--exact-priors", action="store_true",
                        help="bench priors from the truth header (labelled 'exact') instead of the calibration")
    parser.add_argument("--relative-error", type=float, default=0.01,
                        help="relative error of the calibration priors (default 0.01: 'perturbed 1%%')")
    parser.add_argument("--scene", default=None, help="scene file of a campaign folder (default: from its frames)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="scene field override, as for render (repeatable)")
    parser.add_argument("--estimators", default=None, help="comma-separated names (default: every available one)")
    parser.add_argument("--option", dest="options", action="append", default=[], metavar="NAME.KEY=VALUE",
                        help="estimator option, e.g. net.checkpoint=out/finetune/run/best.pt (VALUE parsed as "
                             "JSON when it is JSON, else a string; as evaluate's --set); repeatable")
    parser.add_argument("--work", default="out/spacing", help="folder for rendered campaigns (default out/spacing)")
    parser.add_argument("--workers", type=int, default=1, help="render processes (default 1)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulated test and the prior errors")
    parser.add_argument("--out", default="docs/benchmarks", help="output folder (default docs/benchmarks)")
    parser.add_argument("--no-figures", action="store_true", help="write the JSON only")
    parser.add_argument("--skip-bad-frames", action="store_true",
                        help="leave out campaign frames that are missing or differ from the sha256 their manifest "
                             "records (counted as n_bad_frames in the report) instead of stopping with an error")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _command(args: argparse.Namespace) -> str:
    parts = ["doublespot", "spacing", *args.targets]
    flags = [("--simulated", args.simulated), ("--quick", args.quick), ("--exact-priors", args.exact_priors),
             ("--no-figures", args.no_figures), ("--skip-bad-frames", args.skip_bad_frames)]
    parts += [f for f, on in flags if on]
    for opt, value, default in (("--frames", args.frames, None), ("--sim-frames", args.sim_frames, None),
                                ("--relative-error", args.relative_error, 0.01), ("--seed", args.seed, 0),
                                ("--scene", args.scene, None), ("--estimators", args.estimators, None),
                                ("--spacing-px", args.spacing_px, 49.0),
                                ("--displacement", args.displacement, "uniform"),
                                ("--displacement-px", args.displacement_px, 2.0),
                                ("--out", args.out, "docs/benchmarks")):
        if value != default:
            parts += [opt, str(value)]
    if args.snr_db != [10.0, 20.0, 30.0]:
        parts += ["--snr-db", *[f"{s:g}" for s in args.snr_db]]
    for item in args.overrides:
        parts += ["--set", item]
    for item in args.options:
        parts += ["--option", item]
    return shlex.join(parts)


def _check(args: argparse.Namespace) -> None:
    for name, value, low in (("--frames", args.frames, 2), ("--sim-frames", args.sim_frames, 2),
                             ("--workers", args.workers, 1)):
        if value is not None and value < low:
            raise ValueError(f"{name}={value} must be an integer >= {low}")
    if not 0.0 <= args.relative_error <= 1.0:
        raise ValueError(f"--relative-error={args.relative_error} must be in [0, 1]")


def run(args: argparse.Namespace) -> int:
    import os
    from pathlib import Path

    import numpy as np
    import OpenEXR

    from estimator.evaluate.cli import parse_overrides
    from estimator.spacing import bench, figures, report
    from estimator.spacing.roster import build_roster
    from estimator.spacing.simulated import SimulatedConfig, run_simulated
    from simulator.errors import UsageError, check_output_folder
    from simulator.machine import machine_info
    from simulator.scene import load_scene

    _check(args)
    only = None if args.estimators is None else [n.strip() for n in args.estimators.split(",") if n.strip()]
    options = parse_overrides(args.options, flag="--option")
    targets = list(args.targets)
    simulated = args.simulated
    if not targets and not simulated:
        targets, simulated = list(DEFAULT_SCENES), True
    out = Path(args.out)
    check_output_folder(out)
    # Every target, its scene and its estimators are checked before the simulated test or any rendering.
    plan = []
    for target in targets:
        path = Path(target)
        if path.is_dir():
            scene = bench.find_scene(path, args.scene, args.overrides)
        elif path.is_file():
            scene = load_scene(path, args.overrides)
        else:
            hint = (" (the default targets are relative to the repository root: run there, or name them)"
                    if target in DEFAULT_SCENES else "")
            raise UsageError(f"SCENE_OR_DIR: {target!r} is neither a campaign folder nor a scene file "
                             f"(relative to {os.getcwd()!r}){hint}")
        plan.append((path, scene, path.is_dir(), build_roster(bench.bench_optics(scene), only, options)))
    out.mkdir(parents=True, exist_ok=True)
    sim_section, sim_results = None, []
    if simulated:
        n_sim = args.sim_frames or (QUICK_SIM_FRAMES if args.quick else FULL_SIM_FRAMES)
        sequences = {}
        config = None
        for snr in args.snr_db:
            config = SimulatedConfig(n_frames=n_sim, snr_db=snr, spacing_px=args.spacing_px,
                                     displacement=args.displacement, displacement_px=args.displacement_px)
            roster = build_roster(config.model_optics, only, options)
            result, seq = run_simulated(config, np.random.default_rng([args.seed, 0]), roster)
            sequences[result.name] = report.sequence_dict(result, {"snr_db": snr,
                                                                   "signal_e": seq.signal_e.tolist()})
            sim_results.append((snr, result))
            print(report.table(sequences[result.name]))
        sim_section = {"config": {k: v for k, v in vars(config).items() if k not in ("snr_db", "optics")}
                       | {"optics": config.optics.to_dict(), "snr_db": list(args.snr_db),
                          "seidel_draw": "one vector per spot per sequence, uniform in +-seidel_range_rad"},
                       "seidel_rad": seq.seidel.tolist(), "sequences": sequences}
    bench_section, bench_results = None, []
    for k, (path, scene, is_folder, roster) in enumerate(plan):
        if is_folder:
            folder = path
            n = args.frames or (QUICK_BENCH_FRAMES if args.quick else None)
        else:
            n = args.frames or (QUICK_BENCH_FRAMES if args.quick else scene.sequence.frames)
            folder = bench.render_sequence(path, n, Path(args.work) / scene.scene.name, args.overrides,
                                           workers=args.workers, progress=not args.quiet)
        result, frames = bench.run_bench(folder, scene, np.random.default_rng([args.seed, 1, k]),
                                         args.relative_error, args.exact_priors, n, roster,
                                         skip_bad_frames=args.skip_bad_frames)
        extra = {"n_bad_frames": len(frames.bad_frames), "bad_frames": list(frames.bad_frames)} \
            if args.skip_bad_frames else {}
        entry = report.sequence_dict(result, {"folder": str(folder), "n_missed": frames.n_missed,
                                              "scene_hash": scene.scene_hash,
                                              "relative_error": 0.0 if args.exact_priors else args.relative_error,
                                              **extra})
        bench_section = (bench_section or {}) | {result.name: entry}
        bench_results.append(result)
        print(report.table(entry))
        if frames.bad_frames:
            print(f"WARNING: {len(frames.bad_frames)} bad frame(s) of {folder} left out (--skip-bad-frames): "
                  + ", ".join(frames.bad_frames), file=sys.stderr)
    machine = machine_info(openexr=getattr(OpenEXR, "__version__", "unknown"))
    report.write_json(out / "spacing.json", _command(args), machine, args.seed, sim_section, bench_section, options)
    written = [] if args.no_figures else figures.write_all(out, sim_results, bench_results, 20.0)
    print(f"wrote {out / 'spacing.json'}" + "".join(f", {p}" for p in written))
    return 0
