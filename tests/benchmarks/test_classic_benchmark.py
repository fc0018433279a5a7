"""Classic-estimator benchmark: exact spot maker, seeded noise, a consistent report, no timing limits."""
from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks.classic import (
    ESTIMATORS,
    fallback_spots,
    gaussian_windows,
    markdown_report,
    noisy_spots,
    run_benchmark,
    write_report,
)
from estimator import Flag
from estimator.gfit import GaussianFit

PHOTONS = (100.0, 1000.0)


@pytest.fixture(scope="module")
def result():
    return run_benchmark(timing_spots=64, fallback_spots=60, photons=PHOTONS, repeats=1, seed=11)


def test_spot_maker_matches_the_test_maker_and_holds_its_flux(spots):
    x0, y0 = np.array([15.5, 14.27, 16.9]), np.array([15.5, 16.01, 14.6])
    ours = gaussian_windows(x0, y0, 1.6, 32, 1e4, background_e=2.0)
    np.testing.assert_allclose(ours, spots(x0, y0, sigma=1.6, size=32, flux=1e4, background=2.0),
                               rtol=0, atol=1e-12)
    # Tails beyond 9.6 sigma hold < 1e-20 of the flux; the first moment is the centre to rounding.
    signal = ours - 2.0
    np.testing.assert_allclose(signal.sum(axis=(1, 2)), 1e4, rtol=1e-12)
    np.testing.assert_allclose(signal.sum(axis=1) @ np.arange(32) / 1e4, x0, atol=1e-9)
    np.testing.assert_allclose(signal.sum(axis=2) @ np.arange(32) / 1e4, y0, atol=1e-9)


def test_noisy_spots_are_seeded_and_unbiased():
    a = noisy_spots(200, np.random.default_rng(4), sigma_px=(1.2, 2.5), flux_e=(300.0, 3e4))
    b = noisy_spots(200, np.random.default_rng(4), sigma_px=(1.2, 2.5), flux_e=(300.0, 3e4))
    assert a.windows.dtype == np.float32 and a.windows.shape == (200, 32, 32)
    assert a.windows.tobytes() == b.windows.tobytes()
    assert np.all(np.abs(a.truth_xy - 15.5) <= 1.0)
    assert a.sigma_px.min() >= 1.2 and a.sigma_px.max() <= 2.5
    assert a.flux_e.min() >= 300.0 and a.flux_e.max() <= 3e4
    expected = gaussian_windows(a.truth_xy[:, 0], a.truth_xy[:, 1], a.sigma_px, 32, a.flux_e, 10.0)
    # Shot + read noise have zero mean: the mean residual lies within 5 of its standard deviations.
    sd = np.sqrt((expected + 9.0).sum()) / expected.size
    assert abs((a.windows - expected).mean()) < 5 * sd


def test_report_schema_and_timing_rows(result):
    assert set(result) == {"seed", "timing_set", "fallback_set", "machine_before", "machine_after", "timing",
                           "fallback"}
    assert {"cpu", "logical_cores", "usable_cores", "load_average_1_5_15", "openblas_num_threads"} <= set(
        result["machine_before"])
    assert [row["estimator"] for row in result["timing"]] == list(ESTIMATORS)
    for row in result["timing"]:
        assert row["spots"] == 64 and len(row["cpu_s"]) == len(row["wall_s"]) == row["repeats"] == 1
        assert row["cpu_us_per_spot"] == pytest.approx(np.median(row["cpu_s"]) / 64 * 1e6, rel=1e-12)
        assert row["wall_us_per_spot"] == pytest.approx(np.median(row["wall_s"]) / 64 * 1e6, rel=1e-12)
        assert np.isfinite(row["rmse_px"]) and 0 <= row["fallback"] <= 64


def test_fallback_rows_match_the_flags_of_the_same_spots(result):
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(11).spawn(1 + len(PHOTONS))][1:]
    for row, flux, rng in zip(result["fallback"], PHOTONS, rngs):
        spots = fallback_spots(flux, 60, rng)
        flags = GaussianFit(shape="elliptical").estimate(spots.windows).flags
        assert row["fallback"] == np.count_nonzero(flags & Flag.FALLBACK)
        assert row["not_converged"] == np.count_nonzero(flags & Flag.NOT_CONVERGED)
        assert row["fallback_rate"] == row["fallback"] / 60
        assert row["not_converged_rate"] == row["not_converged"] / 60
        total = 20 * np.log10(flux / np.sqrt(flux + 1024 * (10.0 + 3.0**2)))
        assert row["total_snr_db"] == pytest.approx(total, abs=1e-12)
    faint, bright = result["fallback"]
    assert faint["fallback"] > bright["fallback"] == 0


def test_report_files_round_trip(result, tmp_path):
    js, md = write_report(result, tmp_path, stem="classic-small")
    assert json.loads(js.read_text()) == json.loads(json.dumps(result))
    text = md.read_text()
    assert text == markdown_report(result)
    assert text.count("\n| ") == 4 + len(result["timing"]) + len(result["fallback"])


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="rng"):
        noisy_spots(4, 0)
    with pytest.raises(ValueError, match="flux_e"):
        noisy_spots(4, np.random.default_rng(0), flux_e=(10.0, 1.0))
    with pytest.raises(ValueError, match="sigma_px"):
        gaussian_windows(np.zeros(1), np.zeros(1), 0.0, 8, 1.0)
