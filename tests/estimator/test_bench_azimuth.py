"""scripts/bench_azimuth.py: the page it writes from a result (the run itself is a benchmark)."""
from __future__ import annotations

from script_module import load_script


def _result(ci):
    bins = [{"snr_db_lo": 5.0, "snr_db_hi": 10.0, "n": 10, "rmse_over_crlb": 1.3, "coverage_1sigma": 0.6}]
    row = {"n": 10, "rmse_px": 0.25, "crlb_px": 0.2, "rmse_over_crlb": 1.25, "rmse_over_crlb_ci95": ci,
           "coverage_1sigma": 0.65, "by_snr_bin": bins}
    return {"command": "python scripts/bench_azimuth.py", "n": 100, "seed": 11, "estimators": ["net", "atcog"],
            "machine": {"cpu": "cpu", "logical_cores": 2, "load_average_1_5_15": [0.1, 0.1, 0.1]}, "wall_s": 1.0,
            "rows": [{"azimuth": "pi/2", "results": {"net": row}, "skipped": {"atcog": "no reason"}}]}


def test_the_page_shows_each_ratio_with_its_bootstrap_interval():
    module = load_script("bench_azimuth")
    page = module.markdown(_result([1.11, 1.42]))
    assert "| pi/2 | net | 0.2500 | 1.250 | 1.11-1.42 | 1.30 | 0.650 |" in page
    assert "| pi/2 | atcog | skipped: no reason |" in page
    # a report written before the interval existed, or one of fewer than two spots, shows a dash
    assert "| pi/2 | net | 0.2500 | 1.250 | - | 1.30 | 0.650 |" in module.markdown(_result(None))


def test_a_row_carries_the_reports_interval():
    module = load_script("bench_azimuth")
    report = {"estimators": {"net": {"n": 3, "rmse_px": 0.3, "crlb_px": 0.2, "rmse_over_crlb": 1.5,
                                     "rmse_over_crlb_ci95": [1.2, 1.9], "coverage_1sigma": None,
                                     "by_snr_bin": []}}}
    assert module._row(report, "net")["rmse_over_crlb_ci95"] == [1.2, 1.9]
