"""``doublespot dataset``: generate the synthetic spot data set and print its summary."""
from __future__ import annotations

import argparse
import math


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--n", type=int, default=50_000, help="total samples (default 50000: 35000/7500/7500)")
    p.add_argument("--seed", type=int, default=0, help="master seed (default 0)")
    p.add_argument("--out", required=True, help="output folder (shards, manifest.json, summary.json)")
    p.add_argument("--seidel-range", type=float, default=4 * math.pi,
                   help="each Seidel coefficient uniform in [-R, R] rad (default 4 pi)")
    p.add_argument("--snr-db", type=float, nargs=2, default=(5.0, 30.0), metavar=("LO", "HI"),
                   help="peak SNR range in dB (default 5 30)")
    p.add_argument("--translation", type=float, default=5.0, help="truth within +- this of the centre, px")
    p.add_argument("--window", type=int, default=32, help="window size, px (default 32)")
    p.add_argument("--pixels-per-lambda-f-over-d", type=float, default=1.5, help="spot sampling p (default 1.5)")
    p.add_argument("--w0-over-r", type=float, default=0.4, help="Gaussian beam radius / pupil radius (default 0.4)")
    p.add_argument("--stop", action="store_true", help="hard aperture stop at rho = 1")
    p.add_argument("--background-e", type=float, default=None, help="background e- per pixel")
    p.add_argument("--read-noise-e", type=float, default=None, help="read noise e- rms")
    p.add_argument("--background-range", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="per-sample background uniform in [LO, HI] e- per pixel (e.g. 0 50; replaces --background-e)")
    p.add_argument("--read-noise-range", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="per-sample read noise uniform in [LO, HI] e- rms (e.g. 0 10; replaces --read-noise-e)")
    p.add_argument("--adc", type=float, nargs=3, default=None, metavar=("GAIN", "BITS", "OFFSET"),
                   help="digitise: GAIN e-/ADU, BITS bit depth, OFFSET ADU; windows are stored back in e- "
                        "and read_noise_e holds sqrt(read^2 + GAIN^2/12)")
    p.add_argument("--random-azimuth", action="store_true",
                   help="field azimuth of each sample uniform in [0, 2 pi) (shards gain azimuth_rad)")
    p.add_argument("--azimuth", type=float, default=None, metavar="RAD",
                   help="one field azimuth (rad) for every sample, e.g. 0.7854 for pi/4 (shards gain azimuth_rad; "
                        "not with --random-azimuth)")
    p.add_argument("--shard-size", type=int, default=5_000, help="samples per shard file")
    p.add_argument("--pupil-samples", type=int, default=None, help="numerics: pupil samples N")
    p.add_argument("--subpixel", type=int, default=None, help="numerics: sub-pixel nodes q")
    p.add_argument("--dtype", choices=("float32", "float64"), default=None, help="numerics: precision")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--overwrite", action="store_true",
                   help="--out holds another data set: delete its shards, manifest and summary first "
                        "(without it such a folder is refused)")


def config_from_args(args: argparse.Namespace):
    from ..optics import Numerics
    from .config import DatasetConfig

    numerics = {k: v for k, v in (("pupil_samples", args.pupil_samples), ("subpixel", args.subpixel),
                                  ("dtype", args.dtype)) if v is not None}
    extra = {k: v for k, v in (("background_e", args.background_e), ("read_noise_e", args.read_noise_e))
             if v is not None}
    if args.background_range is not None:
        if args.background_e is not None:
            raise ValueError("--background-e and --background-range: give one of them")
        extra["background_e_range"] = tuple(args.background_range)
    if args.read_noise_range is not None:
        if args.read_noise_e is not None:
            raise ValueError("--read-noise-e and --read-noise-range: give one of them")
        extra["read_noise_e_range"] = tuple(args.read_noise_range)
    if args.adc is not None:
        gain, bits, offset = args.adc
        if bits != int(bits):
            raise ValueError(f"--adc BITS = {bits:g}: must be an integer in [1, 24]")
        extra["adc"] = (gain, int(bits), offset)
    return DatasetConfig(
        random_azimuth=bool(args.random_azimuth),
        azimuth_rad=args.azimuth,
        n=args.n, seed=args.seed, seidel_range_rad=args.seidel_range, snr_db_range=tuple(args.snr_db),
        translation_px=args.translation, window=args.window,
        pixels_per_lambda_f_over_d=args.pixels_per_lambda_f_over_d, w0_over_r=args.w0_over_r,
        stop=args.stop, shard_size=args.shard_size, numerics=Numerics(**numerics), **extra)


def format_summary(summary: dict) -> str:
    rows = [f"data set: {summary['n']} samples in {summary['generation_seconds']:.1f} s "
            f"({summary['spots_per_second']:.0f} spots/s)"]
    for key, label, unit in (("spot_rms_radius_px", "spot rms radius", "px"),
                             ("energy_in_window", "energy in window", ""),
                             ("snr_db", "peak SNR", "dB"), ("signal_e", "signal", "e-"),
                             ("peak_signal_e", "peak-pixel signal", "e-")):
        q = summary[key]
        rows.append(f"  {label:<18} min {q['min']:.4g}  p5 {q['p5']:.4g}  median {q['median']:.4g}  "
                    f"p95 {q['p95']:.4g}  max {q['max']:.4g} {unit}")
    b = summary["cog_bias_rmse_px"]
    rows.append(f"  CoG bias RMSE      x {b['x']:.4f}  y {b['y']:.4f}  total {b['total']:.4f} px")
    return "\n".join(rows)


def run(args: argparse.Namespace) -> int:
    from .generate import generate

    summary = generate(config_from_args(args), args.out, progress=not args.no_progress, overwrite=args.overwrite)
    print(format_summary(summary))
    print(f"wrote {args.out}/manifest.json and summary.json")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="doublespot dataset")
    add_arguments(parser)
    return run(parser.parse_args(argv))
