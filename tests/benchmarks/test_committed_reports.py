"""The reports committed in docs/benchmarks still read the same: each benchmark's Markdown writer, given
the committed JSON, gives back the committed Markdown page."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[2] / "docs" / "benchmarks"


def _load(stem: str) -> tuple[dict, str]:
    if not (DOCS / f"{stem}.json").is_file():
        pytest.skip(f"no committed {stem}.json")
    return json.loads((DOCS / f"{stem}.json").read_text()), (DOCS / f"{stem}.md").read_text()


@pytest.mark.parametrize("stem, module", [("classic-estimators", "classic"), ("exr-io", "exr_io"),
                                          ("render-speed", "render"), ("spot-accuracy-vs-time", "spot_report")])
def test_markdown_of_the_committed_json_is_the_committed_page(stem, module):
    import importlib

    result, page = _load(stem)
    assert importlib.import_module(f"benchmarks.{module}").markdown_report(result) == page


def test_onnx_page_is_rendered_from_its_json():
    """The committed page's first paragraph names the shipped checkpoint by its current file name; every
    other line is the writer's."""
    pytest.importorskip("torch")
    from benchmarks.onnx_throughput import throughput_markdown

    result, page = _load("onnx-throughput")
    ours, theirs = throughput_markdown(result).splitlines(), page.splitlines()
    assert len(ours) == len(theirs)
    assert [a for k, a in enumerate(ours) if k != 2] == [b for k, b in enumerate(theirs) if k != 2]


def test_evaluation_page_table_is_the_reports():
    """docs/evaluation.md's summary table is what scripts/evaluation_table.py makes of the committed
    accuracy-vs-time.json (rerun it with --write after a new evaluation)."""
    from script_module import load_script

    tool = load_script("evaluation_table")
    result, _ = _load("accuracy-vs-time")
    page = (DOCS.parent / "evaluation.md").read_text()
    assert tool.replace(page, tool.table(result)) == page


def test_evaluation_table_orders_rows_and_refuses_mixed_bounds(tmp_path):
    from script_module import load_script

    tool = load_script("evaluation_table")
    row = dict(rmse_x_px=0.1, rmse_y_px=0.1, median_err_px=0.1, p95_err_px=0.2, spots_per_s=1234.4,
               spots_per_s_single=10.0)
    report = {"command": "doublespot evaluate ...", "wall_seconds": 12.0,
              "machine": {"cpu_model": "cpu", "cores": 2, "load_average_start": [0.5], "load_average": [1.5]},
              "estimators": {"a": dict(row, rmse_px=0.2, crlb_px=0.1, rmse_over_crlb=2.0),
                             "b": dict(row, rmse_px=0.3, crlb_px=0.1, rmse_over_crlb=3.0, coverage_1sigma=0.68)}}
    lines = tool.table(report).splitlines()
    assert [ln.split(" | ")[0] for ln in lines[4:]] == ["| b", "| a", "| CRLB"]
    assert "1,234" in lines[4] and lines[4].endswith("| 0.680 |") and lines[5].endswith("|  |")
    report["estimators"]["a"]["crlb_px"] = 0.2
    with pytest.raises(ValueError, match="different spots"):
        tool.table(report)
    doc = tmp_path / "page.md"
    doc.write_text("intro\n")
    assert tool.main(["--report", str(tmp_path / "none.json"), "--doc", str(doc), "--check"]) == 2
    (tmp_path / "r.json").write_text(json.dumps(dict(report, estimators={"a": report["estimators"]["b"]})))
    assert tool.main(["--report", str(tmp_path / "r.json"), "--doc", str(doc), "--write"]) == 2  # no markers
    doc.write_text(f"intro\n{tool.BEGIN}\nold\n{tool.END}\nafter\n")
    assert tool.main(["--report", str(tmp_path / "r.json"), "--doc", str(doc), "--check"]) == 1
    assert tool.main(["--report", str(tmp_path / "r.json"), "--doc", str(doc), "--write"]) == 0
    assert tool.main(["--report", str(tmp_path / "r.json"), "--doc", str(doc), "--check"]) == 0
    assert doc.read_text().startswith("intro\n") and doc.read_text().endswith(f"{tool.END}\nafter\n")
