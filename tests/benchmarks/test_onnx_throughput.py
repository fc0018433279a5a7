"""ONNX throughput benchmark: consistent timing records, torch's thread count restored, the report page."""
from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

from benchmarks.onnx_throughput import (  # noqa: E402
    PAPER_EDGE_PROJECTION,
    benchmark_report,
    main,
    measure_ratio,
    measure_throughput,
    throughput_markdown,
)
from estimator.net.model import AberrationConditionedNet, NetConfig, Normalisation  # noqa: E402
from estimator.net.onnx_export import export_onnx  # noqa: E402
from estimator.net.predict import native_bfloat16  # noqa: E402

torch.set_num_threads(1)

TINY = NetConfig(conv_channels=(4, 4, 8, 8, 8, 8), head_widths=(16, 8))
NORM = Normalisation(image_mean=0.12, image_std=0.21, seidel_scale_rad=4 * np.pi, bias_scale_px=40.0)


BACKENDS = ("pytorch", "onnxruntime") + (("pytorch-bfloat16",) if native_bfloat16(torch.device("cpu")) else ())
"""The backends timed: PyTorch's bfloat16 only where this CPU computes it natively."""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    torch.manual_seed(0)
    model = AberrationConditionedNet(TINY, NORM).eval()
    return model, export_onnx(model, tmp_path_factory.mktemp("onnx") / "tiny.onnx")


def test_throughput_records_are_consistent_and_restore_torch_threads(tiny):
    """Each record's rate is batch / median call time, every case ran at least the minimum number of
    calls, and torch's thread count is what it was before."""
    model, path = tiny
    before = torch.get_num_threads()
    records = measure_throughput(model, path, batches=(1, 8), threads=(1, 2), rng=np.random.default_rng(0),
                                 budget_s=0.05, min_calls=3, warmup=1)
    assert torch.get_num_threads() == before
    assert {(r["backend"], r["threads"], r["batch"]) for r in records} == {
        (b, t, n) for b in BACKENDS for t in (1, 2) for n in (1, 8)}
    for r in records:
        assert r["calls"] >= 3 and r["min_s"] <= r["median_s"]
        assert r["spots_per_s"] == pytest.approx(r["batch"] / r["median_s"], rel=1e-12)
        assert r["latency_ms"] == pytest.approx(1e3 * r["median_s"], rel=1e-12)


def test_throughput_needs_an_explicit_generator_and_valid_cases(tiny):
    model, path = tiny
    with pytest.raises(ValueError, match="rng"):
        measure_throughput(model, path)
    with pytest.raises(ValueError, match="batches"):
        measure_throughput(model, path, batches=(0,), rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="threads"):
        measure_throughput(model, path, threads=(0,), rng=np.random.default_rng(0))


def test_markdown_has_a_row_per_record_and_the_paper_projection():
    records = [{"backend": b, "threads": 1, "batch": n, "calls": 3, "median_s": 1e-3 * n, "min_s": 1e-3 * n,
                "spots_per_s": 1e3, "latency_ms": float(n)} for b in ("pytorch", "onnxruntime") for n in (1, 64)]
    parity = {"n": 8, "max_abs_diff_px": 1e-7, "max_abs_bias_px": 0.5, "tolerance_px": 1.5e-5, "ok": True}
    machine = {"cpu_model": "cpu", "cores": 2, "load_average_before": [0.1, 0.2, 0.3],
               "load_average_after": [0.2, 0.2, 0.3]}
    report = {"command": "python scripts/bench_onnx.py", "model": "tiny", "opset": 17,
              "versions": {"torch": "t", "onnxruntime": "o", "onnx": "x"}, "machine": machine,
              "parity": {"random windows": parity}, "throughput": records,
              "paper_edge_projection": PAPER_EDGE_PROJECTION}
    text = throughput_markdown(report)
    assert text.count("\n| pytorch |") == text.count("\n| onnxruntime |") == 2
    assert "| random windows | 8 |" in text and PAPER_EDGE_PROJECTION["note"] in text


def test_report_holds_parity_throughput_and_the_machine_before_and_after(tiny, tmp_path):
    """The whole report on a tiny network: both parity checks pass, one record per case, the machine record
    with its load average before and after, and a page that renders."""
    model, _ = tiny
    report = benchmark_report(model, "tiny", tmp_path / "tiny.onnx", "python scripts/bench_onnx.py",
                              np.random.default_rng(1), batches=(1, 2), threads=(1,), budget_s=0.01, n_parity=8,
                              n_spots=3)
    assert set(report["parity"]) == {"random windows", "data-set spot windows"}
    assert all(p["ok"] for p in report["parity"].values())
    assert len(report["throughput"]) == 2 * len(BACKENDS)
    machine = report["machine"]
    assert {"cpu_model", "cores", "torch", "torch_threads", "drjit_threads"} <= set(machine)
    assert len(machine["load_average_before"]) == len(machine["load_average_after"]) == 3
    assert "load_average_1_5_15" not in machine
    assert "Model: tiny;" in throughput_markdown(report)


@pytest.mark.parametrize("start_input", [False, True])
def test_throughput_of_a_robust_network_feeds_its_whole_condition(tmp_path, start_input):
    """The robust graph takes six aberration components, two level features and, with the start input,
    two more: the benchmark builds that condition for either network."""
    torch.manual_seed(1)
    config = NetConfig(conv_channels=(4, 4, 8, 8, 8, 8), head_widths=(16, 8), design="robust",
                       start_input=start_input, conv_dropout=0.0, head_dropout=0.0)
    model = AberrationConditionedNet(config, NORM).eval()
    path = export_onnx(model, tmp_path / "robust.onnx")
    records = measure_throughput(model, path, batches=(1, 4), threads=(1,), rng=np.random.default_rng(0),
                                 budget_s=0.02, min_calls=2, warmup=1)
    assert len(records) == 2 * len(BACKENDS) and all(r["spots_per_s"] > 0 for r in records)


def test_ratio_records_pair_two_networks_and_restore_torch_threads(tiny, tmp_path):
    """The interleaved comparison gives one record per (backend, threads) whose ratio lies within its range
    and whose median rates are positive; a robust network can be timed against a paper one, each fed its
    own condition; torch's thread count is what it was before."""
    model, path = tiny
    torch.manual_seed(2)
    config = NetConfig(conv_channels=(4, 4, 8, 8, 8, 8), head_widths=(16, 8), design="robust", start_input=True,
                       conv_dropout=0.0, head_dropout=0.0)
    robust = AberrationConditionedNet(config, NORM).eval()
    robust_path = export_onnx(robust, tmp_path / "robust.onnx")
    before = torch.get_num_threads()
    records = measure_ratio(robust, robust_path, model, path, batch=4, threads=(1, 2), rng=np.random.default_rng(0),
                            rounds=3, calls=1, warmup=1)
    assert torch.get_num_threads() == before
    assert {(r["backend"], r["threads"]) for r in records} == {(b, t) for b in BACKENDS for t in (1, 2)}
    for r in records:
        assert r["rounds"] == 3 and r["calls"] == 1 and r["batch"] == 4
        assert r["ratio_min"] <= r["ratio"] <= r["ratio_max"]
        assert r["spots_per_s"] > 0 and r["baseline_spots_per_s"] > 0


def test_ratio_refuses_bad_cases(tiny):
    model, path = tiny
    with pytest.raises(ValueError, match="rng"):
        measure_ratio(model, path, model, path)
    for name in ("batch", "rounds", "calls"):
        with pytest.raises(ValueError, match=name):
            measure_ratio(model, path, model, path, rng=np.random.default_rng(0), **{name: 0})


def test_report_with_a_baseline_renders_its_ratio_table(tiny, tmp_path):
    model, _ = tiny
    report = benchmark_report(model, "tiny", tmp_path / "tiny.onnx", "python scripts/bench_onnx.py",
                              np.random.default_rng(1), batches=(1, 2), threads=(1,), budget_s=0.01, n_parity=8,
                              n_spots=3, baseline=(model, "tiny again", None), ratio_rounds=2)
    base = report["baseline"]
    assert base["model"] == "tiny again" and base["batch"] == 2 and base["rounds"] == 2
    assert len(base["ratios"]) == len(BACKENDS)
    text = throughput_markdown(report)
    assert "## Against the baseline, interleaved in this process" in text and "Baseline: tiny again." in text
    assert "baseline" not in benchmark_report(model, "tiny", tmp_path / "t2.onnx", "c", np.random.default_rng(1),
                                              batches=(1,), threads=(1,), budget_s=0.01, n_parity=8, n_spots=3)


@pytest.mark.parametrize("argv, field", [
    (["--batch", "0"], "--batch"), (["--threads", "0"], "--threads"), (["--budget-s", "0"], "--budget-s"),
    (["--ratio-rounds", "0"], "--ratio-rounds"),
])
def test_command_refuses_bad_arguments_in_one_line(argv, field, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv + ["--out", str(tmp_path)])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert field in err
    assert not any(tmp_path.iterdir())


def test_command_refuses_a_missing_baseline_in_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--baseline", str(tmp_path / "none.pt"), "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("bench_onnx:") and "none.pt" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()
