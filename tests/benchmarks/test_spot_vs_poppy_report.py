"""scripts/bench_spot_vs_poppy.py: the ratios its summary states, and the committed page is its writer's."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
from script_module import load_script

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def bench():
    return load_script("bench_spot_vs_poppy")


def _row(us, err, n, poppy=False, q=None):
    row = {"us_per_spot": us, "centroid_err_max_px": err, "centroid_err_rms_px": err / 2,
           "pixel_err_max_over_peak": 1e-3, "pupil_samples": n}
    return dict(row, poppy=True, q=q) if poppy else row


def test_summary_takes_the_fastest_rows_within_the_limit_on_each_grid(bench):
    rows = {
        "doublespot SpotModel (N 128, x)": _row(500.0, 1e-6, 128),
        "doublespot SpotModel (default numerics: N 96, x)": _row(300.0, 1e-6, 96),
        "doublespot SpotModel (too coarse, x)": _row(10.0, 1e-3, 64),          # outside the limit: ignored
        "poppy matrix_dft (N 128, 2x2)": _row(2500.0, 2e-4, 128, True, 2),      # outside the limit
        "poppy matrix_dft (N 128, 4x4)": _row(4000.0, 6e-5, 128, True, 4),
        "poppy matrix_dft (N 128, 8x8)": _row(6000.0, 1e-5, 128, True, 8),
        "poppy matrix_dft (N 96, 4x4)": _row(3000.0, 6e-5, 96, True, 4),
    }
    lines = bench.summary_lines(rows)
    assert "4x4, 4000 us): 13.3 x the spot model's fastest (default numerics: N 96), 8.0 x the spot model on the " \
           "same grid." in lines[1]
    assert "N 96" in lines[2] and "10.0 x the spot model's fastest" in lines[2]
    assert lines[2].endswith("10.0 x the spot model on the same grid.")
    rows["doublespot SpotModel (N 128, x)"]["centroid_err_max_px"] = 1.0
    rows["doublespot SpotModel (default numerics: N 96, x)"]["centroid_err_max_px"] = 1.0
    assert bench.summary_lines(rows)[0].startswith("No doublespot row reaches")


def test_committed_page_is_the_writer_s(bench):
    stem = ROOT / "docs" / "benchmarks" / "spot-vs-poppy"
    if not stem.with_suffix(".json").is_file():
        pytest.skip("no committed spot-vs-poppy.json")
    report = json.loads(stem.with_suffix(".json").read_text())
    assert bench.format_markdown(report) == stem.with_suffix(".md").read_text()


def test_ratios_are_medians_of_the_per_round_ratios_with_their_range(bench):
    # Rows timed in the same rounds: the ratio is taken round by round (drift cancels), then its median.
    ours = dict(_row(300.0, 1e-6, 128), us_per_spot_rounds=[100.0, 300.0, 500.0])
    theirs = dict(_row(3000.0, 6e-5, 128, True, 4), us_per_spot_rounds=[900.0, 3000.0, 6000.0])
    assert bench.ratio(theirs, ours) == (10.0, 9.0, 12.0)
    lines = bench.summary_lines({"doublespot SpotModel (N 128, x)": ours, "poppy matrix_dft (N 128, 4x4)": theirs})
    assert "10.0 x [9.0-12.0] the spot model on the same grid." in lines[1]
    # the median of the per-round ratios, not the ratio of the medians (3000 / 300 here by coincidence)
    theirs["us_per_spot_rounds"] = [1100.0, 3000.0, 6000.0]
    assert bench.ratio(theirs, ours)[0] == pytest.approx(11.0)


def test_summary_names_the_fastest_row_by_its_label(bench):
    # Two "auto" rows differ in their tolerance: the summary names the row by its label, not a name prefix.
    rows = {
        "doublespot SpotModel (pupil_samples='auto' -> N 96, x)": dict(_row(200.0, 1e-6, 96), label="auto -> N 96"),
        "doublespot SpotModel (pupil_samples='auto', alias_tolerance 1e-05 -> N 64, x)":
            dict(_row(100.0, 2e-5, 64), label="auto at 1e-05 -> N 64"),
        "poppy matrix_dft (N 128, 4x4)": _row(3000.0, 6e-5, 128, True, 4),
        "poppy matrix_dft (N 64, 4x4)": _row(700.0, 6e-5, 64, True, 4),
    }
    lines = bench.summary_lines(rows)
    assert "30.0 x the spot model's fastest (auto at 1e-05 -> N 64)" in lines[1]
    assert len(lines) == 3      # no poppy row at N 96: that grid is not summarised
    assert "7.0 x the spot model's fastest (auto at 1e-05 -> N 64), 7.0 x the spot model on the same grid." in lines[2]
