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
