"""ONNX deployment benchmark: parity of onnxruntime with PyTorch and CPU throughput of both, batched and
single-spot, with 1 and 2 threads, beside the paper's edge projection (Section 5); with ``--baseline``,
the rate against another network's, the two interleaved in this process (a ratio that the machine's drift
between separate runs does not move).

Writes ``onnx-throughput.{json,md}`` (default into ``docs/benchmarks``); the logic lives in
:mod:`benchmarks.onnx_throughput` (the export and the parity check in :mod:`estimator.net.onnx_export`).
Without ``--checkpoint`` the paper-size network is randomly initialised (seed ``--seed``): throughput does
not depend on the weights.

Usage::

    python scripts/bench_onnx.py [--checkpoint runs/net/best.pt] [--batch 1024] [--threads 1 2]
                                 [--budget-s 3] [--seed 0] [--out docs/benchmarks]
                                 [--baseline estimator/net/checkpoints/net-paper.pt] [--ratio-rounds 5]
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.onnx_throughput import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
