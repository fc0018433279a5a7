"""ONNX deployment benchmark: parity of onnxruntime with PyTorch and CPU throughput of both, batched and
single-spot, with 1 and 2 threads, beside the paper's edge projection (Section 5).

Writes ``onnx-throughput.{json,md}`` (default into ``docs/benchmarks``); the logic lives in
:mod:`estimator.net.onnx_export`. Without ``--checkpoint`` the paper-size network is randomly initialised
(seed ``--seed``): throughput does not depend on the weights.

Usage::

    python scripts/bench_onnx.py [--checkpoint runs/net/best.pt] [--batch 1024] [--threads 1 2]
                                 [--budget-s 3] [--seed 0] [--out docs/benchmarks]
"""
import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=None, help="network to export (default: random paper-size)")
    parser.add_argument("--batch", type=int, default=1024, help="batched case (default 1024); 1 is always timed")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="thread counts (default 1 2)")
    parser.add_argument("--budget-s", type=float, default=3.0, help="seconds per timed case (default 3)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the initialisation and the inputs")
    parser.add_argument("--out", default="docs/benchmarks", help="output folder (default docs/benchmarks)")
    args = parser.parse_args(argv)

    import numpy as np
    import torch

    from estimator.net.checkpoint import load_checkpoint, model_from_checkpoint
    from estimator.net.model import AberrationConditionedNet
    from estimator.net.onnx_export import benchmark_report, throughput_markdown

    if args.checkpoint is None:
        torch.manual_seed(args.seed)
        model, label = AberrationConditionedNet(), f"paper-size network, random initialisation (seed {args.seed})"
        metadata = None
    else:
        state = load_checkpoint(args.checkpoint)
        model = model_from_checkpoint(state)
        metadata = {k: state[k] for k in ("input_range", "optics") if state.get(k) is not None}
        label = (f"checkpoint {args.checkpoint} (epoch {state['epoch'] + 1}, best validation RMSE "
                 f"{state['best_val_rmse_px']:.3g} px, condition token: {model.config.condition})")
    command = "python scripts/bench_onnx.py" + "".join(f" {a}" for a in (argv if argv is not None else sys.argv[1:]))
    with tempfile.TemporaryDirectory() as tmp:
        report = benchmark_report(model, label, Path(tmp) / "model.onnx", command, np.random.default_rng(args.seed),
                                  batches=(1, args.batch), threads=tuple(args.threads), budget_s=args.budget_s,
                                  metadata=metadata)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "onnx-throughput.json").write_text(json.dumps(report, indent=2) + "\n")
    (out / "onnx-throughput.md").write_text(throughput_markdown(report))
    print(throughput_markdown(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
