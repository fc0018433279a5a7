"""The benchmark harness: timer, machine record, atomic report writer."""
from __future__ import annotations

import json
import os

import pytest

from benchmarks.harness import LIBRARIES, Timer, load_average, machine_record, time_calls, write_report
from simulator.io.atomic import is_partial_name

#: Keys of the machine records of the reports in docs/benchmarks (the three earlier formats).
REPORT_KEYS = {
    "classic-estimators, exr-io, render-speed": {"cpu", "logical_cores", "usable_cores", "load_average_1_5_15",
                                                 "python", "numpy"},
    "onnx-throughput": {"cpu_model", "cores", "platform", "python", "numpy", "drjit", "drjit_threads", "torch",
                        "torch_threads"},
    "spot-accuracy-vs-time": {"cpu_model", "cores", "drjit_threads", "platform", "python"},
}


def test_timer_measures_wall_and_cpu_time_and_calls_sync_around_the_block():
    calls = []
    with Timer(sync=lambda: calls.append("sync")) as t:
        calls.append("block")
        sum(i * i for i in range(20000))
    assert calls == ["sync", "block", "sync"]
    assert t.wall_s > 0 and t.cpu_s >= 0
    manual = Timer().start()
    assert manual.stop() is manual and manual.wall_s >= 0


def test_time_calls_warms_up_repeats_and_keeps_the_last_result():
    count = []

    def fn():
        count.append(1)
        return len(count)

    timed = time_calls(fn, 3, warmup=2)
    assert len(count) == 5 and timed.calls == 3 and timed.result == 5
    assert len(timed.wall_s) == len(timed.cpu_s) == 3
    assert timed.min_wall_s <= timed.median_wall_s
    # With a budget it keeps calling until the budget is spent, at least `repeats` times.
    budget = time_calls(lambda: None, 1, budget_s=0.02)
    assert budget.calls >= 1 and sum(budget.wall_s) <= 1.0


def test_time_calls_refuses_bad_counts():
    for kwargs, match in (({"repeats": 0}, "repeats"), ({"warmup": -1}, "warmup"),
                          ({"budget_s": float("inf")}, "budget_s"), ({"budget_s": -1.0}, "budget_s")):
        with pytest.raises(ValueError, match=match):
            time_calls(lambda: None, **kwargs)


def test_machine_record_is_a_superset_of_every_report_format():
    record = machine_record(libraries=("drjit", "torch", "scipy", "openexr"), note="x")
    for report, keys in REPORT_KEYS.items():
        assert keys <= set(record), (report, keys - set(record))
    assert record["cpu"] == record["cpu_model"] and record["logical_cores"] == record["cores"] == os.cpu_count()
    assert 1 <= record["usable_cores"] <= record["cores"]
    assert record["note"] == "x" and record["openblas_num_threads"] == os.environ.get("OPENBLAS_NUM_THREADS")
    assert len(record["load_average_1_5_15"]) == 3
    json.dumps(record)
    assert set(machine_record()) == set(machine_record()) and "torch" not in machine_record()
    with pytest.raises(ValueError, match="libraries"):
        machine_record(libraries=("tensorflow",))
    assert set(LIBRARIES) == {"scipy", "openexr", "drjit", "torch"}


def test_load_average_is_three_rounded_numbers():
    load = load_average()
    assert len(load) == 3 and all(v == round(v, 2) >= 0 for v in load)


def test_write_report_writes_json_markdown_and_figures_atomically(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    out = tmp_path / "new"
    paths = write_report(out, "demo", {"a": [1, 2], "b": 0.5}, "# Demo\n", figures={"demo.png": fig})
    assert paths == [out / "demo.json", out / "demo.md", out / "demo.png"]
    assert paths[0].read_text() == json.dumps({"a": [1, 2], "b": 0.5}, indent=2) + "\n"
    assert paths[1].read_text() == "# Demo\n"
    assert paths[2].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not plt.fignum_exists(fig.number)
    assert not [p for p in os.listdir(out) if is_partial_name(p)]
    custom = write_report(out, "other", {"x": object()}, "", indent=1, default=lambda v: "obj")
    assert custom[0].read_text() == '{\n "x": "obj"\n}\n'
