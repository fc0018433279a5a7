"""``doublespot export-onnx``: export a trained network to ONNX and check it against PyTorch."""
from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True, help="checkpoint written by `doublespot train` (best.pt)")
    parser.add_argument("--out", required=True, help="ONNX file to write (e.g. model.onnx)")
    parser.add_argument("--opset", type=int, default=17, help="ONNX opset, 17 to 20 (default 17)")
    parser.add_argument("--check-windows", type=int, default=64,
                        help="random windows of the parity check against PyTorch (default 64; 0 skips it)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the parity check's windows (default 0)")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from estimator.net.checkpoint import load_checkpoint, model_from_checkpoint
    from estimator.net.onnx_export import OnnxPredictor, export_checkpoint, parity, random_inputs, robust_parity

    if args.check_windows < 0:
        raise ValueError(f"--check-windows = {args.check_windows}: must be >= 0")
    path = export_checkpoint(args.checkpoint, args.out, opset=args.opset)
    predictor = OnnxPredictor(path)
    if predictor.design == "robust":
        variant = "robust (net)" if predictor.condition else "robust, no condition token"
        io = ("inputs windows (B,32,32) float32 prepared, condition (B,8) float32 -> offset (B,4) float32 "
              "(estimator.net.inputs prepares them)")
    else:
        variant = "paper (net-paper)" if predictor.condition else "net-notoken (priors input unused)"
        io = "inputs windows (B,32,32) float32 e-, priors (B,5) float32 rad -> bias_px (B,2) float32 px"
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB): opset {args.opset}, {variant}; {io}")
    if args.check_windows == 0:
        return 0
    model = model_from_checkpoint(load_checkpoint(args.checkpoint))
    windows, priors = random_inputs(args.check_windows, np.random.default_rng(args.seed))
    check = robust_parity if predictor.design == "robust" else parity
    result = check(model, predictor, windows, priors)
    print(f"parity on {result['n']} random windows: max |onnxruntime - pytorch| = {result['max_abs_diff_px']:.2e} px "
          f"(largest bias {result['max_abs_bias_px']:.3g} px, bound {result['tolerance_px']:.2e} px)")
    if not result["ok"]:
        print(f"error: {path} differs from the checkpoint by more than the bound", file=sys.stderr)
        return 1
    return 0
