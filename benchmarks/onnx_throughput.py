"""CPU throughput of the exported network: PyTorch eval mode and onnxruntime on the same graph, beside
the paper's edge projection, with the parity of the export (:mod:`estimator.net.onnx_export`).

:func:`benchmark_report` exports a network, checks parity on random and data-set windows
(:func:`~estimator.net.onnx_export.parity`, or :func:`~estimator.net.onnx_export.robust_parity` for a
robust network), times the bare forward calls (:func:`measure_throughput`) and returns the report that
:func:`throughput_markdown` renders; :func:`main` is the command line of ``scripts/bench_onnx.py``, which
writes ``onnx-throughput.{json,md}``.
"""
from __future__ import annotations

import argparse
import copy
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from benchmarks.harness import load_average, machine_record, time_calls, write_report
from estimator.net.model import N_ABERRATION, N_CONDITION_ROBUST, AberrationConditionedNet, condition_width
from estimator.net.onnx_export import (
    ONNX_OPSET,
    PARITY_ATOL_PX,
    PARITY_RTOL,
    OnnxPredictor,
    export_onnx,
    parity,
    random_inputs,
    robust_parity,
    spot_inputs,
)
from estimator.net.predict import native_bfloat16

__all__ = ["PAPER_EDGE_PROJECTION", "measure_throughput", "throughput_markdown", "benchmark_report", "main"]

PAPER_EDGE_PROJECTION = {
    "source": "paper Section 5 (projection, not a measurement)",
    "assumed_compute_tops": 5.0,
    "single_spot_latency_ms": (0.1, 0.5),
    "throughput_hz": (2_000.0, 10_000.0),
    "note": "5 TOPS space-grade edge processor with an order-of-magnitude penalty for memory bandwidth "
            "and data transfer; 2.27 M parameters, 0.115 GFLOPs per forward pass",
}
"""The paper's edge-hardware projection, the reference the measured CPU numbers are set beside."""


def measure_throughput(model: AberrationConditionedNet, onnx_path: str | Path, batches: tuple[int, ...] = (1, 1024),
                       threads: tuple[int, ...] = (1, 2), rng: np.random.Generator | None = None,
                       budget_s: float = 3.0, min_calls: int = 3, warmup: int = 2) -> list[dict[str, Any]]:
    """CPU throughput and latency of PyTorch eval mode and onnxruntime on the same network.

    For each thread count and batch size, each backend's bare forward call (a ``torch.inference_mode``
    call of the model on float32 tensors; on a CPU with native bfloat16, the same call under
    ``torch.autocast`` in bfloat16 as ``NetPredictor(precision="bfloat16")`` runs it, backend
    ``pytorch-bfloat16``; ``InferenceSession.run`` on float32 arrays; no conversion or float64 wrapping)
    is timed with :func:`benchmarks.harness.time_calls` (``time.perf_counter``) after
    ``warmup`` calls, repeated until ``budget_s`` seconds and ``min_calls`` calls. The cost does not
    depend on the pixel values (the graph has no data-dependent branch), so the inputs are
    :func:`~estimator.net.onnx_export.random_inputs`.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the inputs (required).

    Returns
    -------
    list of dict
        One record per (backend, threads, batch): ``calls``, ``median_s`` and ``min_s`` per call,
        ``spots_per_s`` = batch / median, ``latency_ms`` = median per call in ms. torch's thread count is
        restored afterwards.
    """
    if rng is None:
        raise ValueError("rng: an explicit numpy.random.Generator is required")
    for b in batches:
        if b < 1:
            raise ValueError(f"batches: {b} must be >= 1")
    for t in threads:
        if t < 1:
            raise ValueError(f"threads: {t} must be >= 1")
    # The layout NetPredictor runs the network in on the CPU (channels last).
    net = copy.deepcopy(model).to("cpu").eval().to(memory_format=torch.channels_last)
    width = condition_width(net.config)
    windows, priors = random_inputs(max(batches), rng)
    if net.config.design == "robust":
        # six aberration components, two level features and, with start_input, the start's two features
        parts = [rng.uniform(-np.pi, np.pi, (max(batches), N_ABERRATION)), rng.uniform(-2.0, 0.0, (max(batches), 2))]
        if width > N_CONDITION_ROBUST:
            parts.append(rng.uniform(-0.5, 0.5, (max(batches), width - N_CONDITION_ROBUST)))
        priors = np.concatenate(parts, axis=1)
    bfloat16 = native_bfloat16(torch.device("cpu"))
    saved = torch.get_num_threads()
    records = []
    try:
        for t in threads:
            torch.set_num_threads(t)
            session = OnnxPredictor(onnx_path, threads=t).session
            names = [i.name for i in session.get_inputs()]
            output = session.get_outputs()[0].name
            for b in batches:
                w32, s32 = windows[:b], priors[:b].astype(np.float32)
                wt, st = torch.from_numpy(w32), torch.from_numpy(s32)

                def torch_call():
                    with torch.inference_mode():
                        net(wt, st)

                def torch_bf16_call():
                    with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
                        net(wt, st)

                def onnx_call():
                    session.run([output], {names[0]: w32, names[1]: s32})

                calls = [("pytorch", torch_call), ("onnxruntime", onnx_call)]
                if bfloat16:
                    calls.insert(1, ("pytorch-bfloat16", torch_bf16_call))
                for backend, call in calls:
                    timed = time_calls(call, min_calls, warmup=warmup, budget_s=budget_s)
                    median = timed.median_wall_s
                    records.append({"backend": backend, "threads": t, "batch": b, "calls": timed.calls,
                                    "median_s": median, "min_s": timed.min_wall_s, "spots_per_s": b / median,
                                    "latency_ms": 1e3 * median})
    finally:
        torch.set_num_threads(saved)
    return records


def _ms(value: float) -> str:
    return f"{value:,.0f}" if value >= 100 else f"{value:.3g}"


def throughput_markdown(report: dict[str, Any]) -> str:
    """The Markdown page of a throughput report (the dict written by ``scripts/bench_onnx.py``)."""
    m, paper = report["machine"], report["paper_edge_projection"]
    lines = [
        "# ONNX deployment: parity and CPU throughput", "",
        f"Regenerate with `{report['command']}`. Model: {report['model']}; opset {report['opset']}; "
        f"torch {report['versions']['torch']}, onnxruntime {report['versions']['onnxruntime']}, "
        f"onnx {report['versions']['onnx']}.", "",
        f"Machine: {m['cpu_model']}, {m['cores']} logical cores, **shared with other work**: load average "
        f"{m['load_average_before']} (1, 5, 15 min) before and {m['load_average_after']} after. "
        "Timings on a loaded machine are upper bounds of the idle ones.", "",
        "## Parity (onnxruntime vs PyTorch eval mode, float32)", "",
        "| inputs | windows | max abs difference (px) | max abs bias (px) | bound (px) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for name, p in report["parity"].items():
        lines.append(f"| {name} | {p['n']} | {p['max_abs_diff_px']:.2e} | {p['max_abs_bias_px']:.3g} | "
                     f"{p['tolerance_px']:.2e} |")
    lines += ["", "## Throughput (bare forward call, CPU)", "",
              "| backend | threads | batch | calls | latency per call (ms, median) | spots/s |",
              "| --- | --- | --- | --- | --- | --- |"]
    for r in report["throughput"]:
        lines.append(f"| {r['backend']} | {r['threads']} | {r['batch']} | {r['calls']} | {_ms(r['latency_ms'])} | "
                     f"{r['spots_per_s']:,.0f} |")
    lo, hi = paper["single_spot_latency_ms"]
    flo, fhi = paper["throughput_hz"]
    lines += ["", "## Beside the paper's edge projection", "",
              "| | single-spot latency (ms) | spots/s |", "| --- | --- | --- |",
              f"| **paper, projected** ({paper['assumed_compute_tops']:g} TOPS edge processor, Section 5; not "
              f"a measurement) | {lo:g} to {hi:g} | {flo:,.0f} to {fhi:,.0f} |"]
    for r in report["throughput"]:
        if r["batch"] == 1 or r["batch"] == max(x["batch"] for x in report["throughput"]):
            label = "single spot" if r["batch"] == 1 else f"batch {r['batch']}"
            lines.append(f"| ours, measured: {r['backend']}, {r['threads']} thread(s), {label} | "
                         f"{_ms(r['latency_ms'] if r['batch'] == 1 else r['latency_ms'] / r['batch'])}"
                         f"{'' if r['batch'] == 1 else ' (per spot)'} | {r['spots_per_s']:,.0f} |")
    lines += ["", paper["note"] + ".", ""]
    return "\n".join(lines)


def benchmark_report(model: AberrationConditionedNet, model_label: str, onnx_path: str | Path, command: str,
                     rng: np.random.Generator, batches: tuple[int, ...] = (1, 1024), threads: tuple[int, ...] = (1, 2),
                     budget_s: float = 3.0, n_parity: int = 256, n_spots: int = 64,
                     metadata: dict[str, Any] | None = None) -> dict[str, Any]:
    """Export ``model`` to ``onnx_path``, check parity on :func:`~estimator.net.onnx_export.random_inputs`
    and :func:`~estimator.net.onnx_export.spot_inputs`, measure throughput (:func:`measure_throughput`) and return the report that
    :func:`throughput_markdown` renders, with the machine (:func:`benchmarks.harness.machine_record` with
    Dr.Jit and PyTorch, its load average before and after) and versions."""
    import onnx
    import onnxruntime

    machine = machine_record(libraries=("drjit", "torch"))
    load_before = machine.pop("load_average_1_5_15")
    export_onnx(model, onnx_path, metadata=metadata)
    predictor = OnnxPredictor(onnx_path)
    check = robust_parity if model.config.design == "robust" else parity
    report_parity = {
        "random windows": check(model, predictor, *random_inputs(n_parity, rng)),
        "data-set spot windows": check(model, predictor, *spot_inputs(n_spots, seed=int(rng.integers(2**31)))),
    }
    records = measure_throughput(model, onnx_path, batches=batches, threads=threads, rng=rng, budget_s=budget_s)
    machine["load_average_before"] = load_before
    machine["load_average_after"] = load_average()
    return {
        "command": command, "model": model_label, "opset": ONNX_OPSET,
        "versions": {"torch": torch.__version__, "onnxruntime": onnxruntime.__version__, "onnx": onnx.__version__},
        "machine": machine, "parity": report_parity,
        "parity_bound": f"{PARITY_ATOL_PX:g} px + {PARITY_RTOL:g} x max|bias|",
        "throughput": records, "timing": {"budget_s_per_case": budget_s, "clock": "time.perf_counter",
                                          "statistic": "median seconds per call"},
        "paper_edge_projection": PAPER_EDGE_PROJECTION,
    }


def main(argv: list[str] | None = None) -> int:
    """Command line of ``scripts/bench_onnx.py``."""
    parser = argparse.ArgumentParser(description="ONNX deployment benchmark: parity of onnxruntime with PyTorch "
                                                 "and CPU throughput of both")
    parser.add_argument("--checkpoint", default=None, help="network to export (default: random paper-size)")
    parser.add_argument("--batch", type=int, default=1024, help="batched case (default 1024); 1 is always timed")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="thread counts (default 1 2)")
    parser.add_argument("--budget-s", type=float, default=3.0, help="seconds per timed case (default 3)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the initialisation and the inputs")
    parser.add_argument("--out", default="docs/benchmarks", help="output folder (default docs/benchmarks)")
    args = parser.parse_args(argv)

    from estimator.net.checkpoint import load_checkpoint, model_from_checkpoint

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
    write_report(args.out, "onnx-throughput", report, throughput_markdown(report))
    print(throughput_markdown(report))
    return 0
