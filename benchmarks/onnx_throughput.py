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

__all__ = ["PAPER_EDGE_PROJECTION", "measure_throughput", "measure_ratio", "throughput_markdown", "benchmark_report",
           "main"]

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
    _check_rng_threads(rng, threads)
    for b in batches:
        if b < 1:
            raise ValueError(f"batches: {b} must be >= 1")
    net = _cpu_eval(model)
    windows, priors = _inputs(net, max(batches), rng)
    saved = torch.get_num_threads()
    records = []
    try:
        for t in threads:
            torch.set_num_threads(t)
            session = OnnxPredictor(onnx_path, threads=t).session
            for b in batches:
                for backend, call in _backend_calls(net, session, windows[:b], priors[:b]):
                    timed = time_calls(call, min_calls, warmup=warmup, budget_s=budget_s)
                    median = timed.median_wall_s
                    records.append({"backend": backend, "threads": t, "batch": b, "calls": timed.calls,
                                    "median_s": median, "min_s": timed.min_wall_s, "spots_per_s": b / median,
                                    "latency_ms": 1e3 * median})
    finally:
        torch.set_num_threads(saved)
    return records


def _check_rng_threads(rng: np.random.Generator | None, threads: tuple[int, ...]) -> None:
    """The checks both timings share: an explicit generator, thread counts >= 1 (``ValueError``)."""
    if rng is None:
        raise ValueError("rng: an explicit numpy.random.Generator is required")
    for t in threads:
        if t < 1:
            raise ValueError(f"threads: {t} must be >= 1")


def _cpu_eval(model: AberrationConditionedNet) -> AberrationConditionedNet:
    """A CPU eval-mode copy of ``model`` in the layout NetPredictor runs it in (channels last)."""
    return copy.deepcopy(model).to("cpu").eval().to(memory_format=torch.channels_last)


def _inputs(net: AberrationConditionedNet, batch: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``batch`` float32 windows and the condition ``net`` takes: the five-number prior (paper design), or
    six aberration components, two level features and, with the start input, two start features (robust).
    The cost does not depend on the values (the graph has no data-dependent branch)."""
    windows, priors = random_inputs(batch, rng)
    if net.config.design == "robust":
        width = condition_width(net.config)
        parts = [rng.uniform(-np.pi, np.pi, (batch, N_ABERRATION)), rng.uniform(-2.0, 0.0, (batch, 2))]
        if width > N_CONDITION_ROBUST:
            parts.append(rng.uniform(-0.5, 0.5, (batch, width - N_CONDITION_ROBUST)))
        priors = np.concatenate(parts, axis=1)
    return windows.astype(np.float32), priors.astype(np.float32)


def _backend_calls(net: AberrationConditionedNet, session: Any, w32: np.ndarray,
                   s32: np.ndarray) -> list[tuple[str, Any]]:
    """``(backend, call)`` of each backend's bare forward call on these inputs: PyTorch in float32, in
    bfloat16 on a CPU that has it natively, and onnxruntime's ``InferenceSession.run``."""
    names = [i.name for i in session.get_inputs()]
    output = session.get_outputs()[0].name
    wt, st = torch.from_numpy(np.ascontiguousarray(w32)), torch.from_numpy(np.ascontiguousarray(s32))

    def torch_call():
        with torch.inference_mode():
            net(wt, st)

    def torch_bf16_call():
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
            net(wt, st)

    def onnx_call():
        session.run([output], {names[0]: w32, names[1]: s32})

    calls = [("pytorch", torch_call), ("onnxruntime", onnx_call)]
    if native_bfloat16(torch.device("cpu")):
        calls.insert(1, ("pytorch-bfloat16", torch_bf16_call))
    return calls


def measure_ratio(model: AberrationConditionedNet, onnx_path: str | Path, baseline: AberrationConditionedNet,
                  baseline_onnx_path: str | Path, batch: int = 1024, threads: tuple[int, ...] = (2,),
                  rng: np.random.Generator | None = None, rounds: int = 5, calls: int = 2,
                  warmup: int = 2) -> list[dict[str, Any]]:
    """Throughput of ``model`` against ``baseline``, interleaved in this process: the ratio of their rates.

    Two benchmarks run one after the other see different machine states (on a shared VM the rates drift
    by tens of percent between runs), so for each thread count and backend (as in
    :func:`measure_throughput`) the two networks' bare forward calls on ``batch`` spots alternate in
    ``rounds`` rounds, in the order ABBA ABBA ... (A = ``model``): each round times ``calls`` calls of
    each, after ``warmup`` untimed calls of both, and gives one ratio of the medians. Drift slower than a
    round cancels in the ratio.

    Returns
    -------
    list of dict
        One record per (backend, threads): ``ratio`` (median over the rounds of model rate / baseline
        rate), ``ratio_min`` and ``ratio_max`` over the rounds, ``spots_per_s`` and
        ``baseline_spots_per_s`` (median over the rounds), ``rounds``, ``calls`` and ``batch``. torch's
        thread count is restored afterwards.
    """
    _check_rng_threads(rng, threads)
    for name, value in (("batch", batch), ("rounds", rounds), ("calls", calls)):
        if isinstance(value, bool) or int(value) != value or value < 1:
            raise ValueError(f"{name}: {value!r} must be an integer >= 1")
    nets = (_cpu_eval(model), _cpu_eval(baseline))
    inputs = [_inputs(net, batch, rng) for net in nets]
    saved = torch.get_num_threads()
    records = []
    try:
        for t in threads:
            torch.set_num_threads(t)
            sessions = [OnnxPredictor(p, threads=t).session for p in (onnx_path, baseline_onnx_path)]
            pairs = [_backend_calls(net, session, *xs) for net, session, xs in zip(nets, sessions, inputs)]
            for (backend, call_a), (_, call_b) in zip(*pairs):
                for call in (call_a, call_b):
                    for _ in range(warmup):
                        call()
                rate_a, rate_b = [], []
                for r in range(rounds):
                    order = ((call_a, rate_a), (call_b, rate_b))
                    for call, rates in (order if r % 2 == 0 else order[::-1]):
                        rates.append(batch / time_calls(call, calls).median_wall_s)
                ratios = np.asarray(rate_a) / np.asarray(rate_b)
                records.append({"backend": backend, "threads": t, "batch": batch, "rounds": rounds,
                                "calls": calls, "ratio": float(np.median(ratios)),
                                "ratio_min": float(ratios.min()), "ratio_max": float(ratios.max()),
                                "spots_per_s": float(np.median(rate_a)),
                                "baseline_spots_per_s": float(np.median(rate_b))})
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
    if report.get("baseline") is not None:
        base = report["baseline"]
        lines += ["", "## Against the baseline, interleaved in this process", "",
                  f"Baseline: {base['model']}. The two networks' bare forward calls on {base['batch']} spots "
                  f"alternate (ABBA) in {base['rounds']} rounds of {base['calls']} calls each; the ratio is the "
                  "median over the rounds of this model's rate over the baseline's, with its range.", "",
                  "| backend | threads | spots/s | baseline spots/s | ratio (median) | ratio range |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for r in base["ratios"]:
            lines.append(f"| {r['backend']} | {r['threads']} | {r['spots_per_s']:,.0f} | "
                         f"{r['baseline_spots_per_s']:,.0f} | {r['ratio']:.2f} | "
                         f"{r['ratio_min']:.2f}-{r['ratio_max']:.2f} |")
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
                     metadata: dict[str, Any] | None = None,
                     baseline: tuple[AberrationConditionedNet, str, dict[str, Any] | None] | None = None,
                     ratio_rounds: int = 5) -> dict[str, Any]:
    """Export ``model`` to ``onnx_path``, check parity on :func:`~estimator.net.onnx_export.random_inputs`
    and :func:`~estimator.net.onnx_export.spot_inputs`, measure throughput (:func:`measure_throughput`) and return the report that
    :func:`throughput_markdown` renders, with the machine (:func:`benchmarks.harness.machine_record` with
    Dr.Jit and PyTorch, its load average before and after) and versions. With ``baseline`` (a network,
    its label and its ONNX metadata) the report's ``baseline`` also holds :func:`measure_ratio` of the two
    at the largest batch, every thread count, ``ratio_rounds`` rounds."""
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
    against = None
    if baseline is not None:
        base_model, base_label, base_metadata = baseline
        base_path = Path(onnx_path).with_name(Path(onnx_path).stem + "-baseline.onnx")
        export_onnx(base_model, base_path, metadata=base_metadata)
        ratios = measure_ratio(model, onnx_path, base_model, base_path, batch=max(batches), threads=threads,
                               rng=rng, rounds=ratio_rounds)
        against = {"model": base_label, "batch": max(batches), "rounds": ratio_rounds, "calls": ratios[0]["calls"],
                   "ratios": ratios}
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
        **({} if against is None else {"baseline": against}),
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
    parser.add_argument("--baseline", default=None, metavar="CHECKPOINT",
                        help="also time this network against the checkpoint's, interleaved in this process, "
                             "and report the ratio of their rates, e.g. estimator/net/checkpoints/net-paper.pt")
    parser.add_argument("--ratio-rounds", type=int, default=5,
                        help="rounds of the interleaved comparison with --baseline (default 5)")
    args = parser.parse_args(argv)
    if args.batch < 1:
        parser.error(f"--batch {args.batch}: must be >= 1")
    if any(t < 1 for t in args.threads):
        parser.error(f"--threads {args.threads}: each must be >= 1")
    if not args.budget_s > 0:
        parser.error(f"--budget-s {args.budget_s:g}: must be > 0")
    if args.ratio_rounds < 1:
        parser.error(f"--ratio-rounds {args.ratio_rounds}: must be >= 1")

    from estimator.net.checkpoint import load_checkpoint, model_from_checkpoint

    def load(path: str) -> tuple[AberrationConditionedNet, str, dict[str, Any]]:
        try:
            state = load_checkpoint(path)
        except (ValueError, OSError) as err:
            parser.exit(2, f"bench_onnx: {err}\n")
        model = model_from_checkpoint(state)
        metadata = {k: state[k] for k in ("input_range", "optics") if state.get(k) is not None}
        label = (f"checkpoint {path} (epoch {state['epoch'] + 1}, best validation RMSE "
                 f"{state['best_val_rmse_px']:.3g} px, condition token: {model.config.condition})")
        return model, label, metadata

    if args.checkpoint is None:
        torch.manual_seed(args.seed)
        model, label = AberrationConditionedNet(), f"paper-size network, random initialisation (seed {args.seed})"
        metadata = None
    else:
        model, label, metadata = load(args.checkpoint)
    baseline = None if args.baseline is None else load(args.baseline)
    command = "python scripts/bench_onnx.py" + "".join(f" {a}" for a in (argv if argv is not None else sys.argv[1:]))
    with tempfile.TemporaryDirectory() as tmp:
        report = benchmark_report(model, label, Path(tmp) / "model.onnx", command, np.random.default_rng(args.seed),
                                  batches=(1, args.batch), threads=tuple(args.threads), budget_s=args.budget_s,
                                  metadata=metadata, baseline=baseline, ratio_rounds=args.ratio_rounds)
    write_report(args.out, "onnx-throughput", report, throughput_markdown(report))
    print(throughput_markdown(report))
    return 0
