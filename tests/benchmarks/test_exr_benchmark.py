"""EXR frame-cost benchmark: seeded frames, a consistent report (sizes, ratios, medians), no timing limits."""
from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks.exr_io import (
    FRAME_KINDS,
    FrameRecipe,
    benchmark_frames,
    markdown_report,
    run_benchmark,
    time_frame_io,
    write_report,
)

SMALL = FrameRecipe(size_px=256)
ROW_KEYS = {"frame", "integer_valued", "compression", "repeats", "write_ms", "read_ms", "write_median_ms",
            "read_median_ms", "size_bytes", "raw_pixel_bytes", "compression_ratio"}
MACHINE_KEYS = {"cpu", "logical_cores", "usable_cores", "load_average_1_5_15", "file_system", "python", "numpy",
                "openexr", "openexr_global_threads"}


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    return run_benchmark(SMALL, ("ZIP", "PIZ", "NONE"), repeats=1, seed=3,
                         folder=tmp_path_factory.mktemp("exr_bench"))


def test_frames_are_seeded_and_of_the_declared_kinds():
    a = benchmark_frames(SMALL, np.random.default_rng(5))
    b = benchmark_frames(SMALL, np.random.default_rng(5))
    c = benchmark_frames(SMALL, np.random.default_rng(6))
    assert tuple(a) == FRAME_KINDS
    for kind in FRAME_KINDS:
        assert a[kind].dtype == np.float32 and a[kind].shape == (256, 256)
        assert a[kind].tobytes() == b[kind].tobytes()
        assert a[kind].tobytes() != c[kind].tobytes()
    noisy, adc = a["noisy_float_e"], a["adc_counts"]
    assert np.mean(noisy != np.rint(noisy)) > 0.99
    assert np.all(adc == np.rint(adc)) and adc.min() >= 0 and adc.max() <= 2**SMALL.adc_bits - 1
    # Mean charge = background + both spots' flux spread over the frame; shot + read noise on 65536 pixels
    # make the frame mean uncertain by ~0.03 e-, spot pixels add ~0.05 e-.
    expected_mean = SMALL.background_e + 2 * SMALL.spot_signal_e / SMALL.size_px**2
    assert abs(noisy.mean() - expected_mean) < 0.3


def test_report_has_every_case_with_consistent_sizes(result):
    assert set(result) == {"recipe", "seed", "repeats", "machine_before", "machine_after", "rows"}
    assert MACHINE_KEYS <= set(result["machine_before"]) == set(result["machine_after"])
    assert [(r["frame"], r["compression"]) for r in result["rows"]] == [
        (kind, name) for kind in FRAME_KINDS for name in ("ZIP", "PIZ", "NONE")]
    for row in result["rows"]:
        assert set(row) == ROW_KEYS
        assert row["raw_pixel_bytes"] == 4 * 256 * 256
        assert row["compression_ratio"] == pytest.approx(row["raw_pixel_bytes"] / row["size_bytes"], rel=1e-12)
        assert len(row["write_ms"]) == len(row["read_ms"]) == row["repeats"] == 1
        assert row["write_median_ms"] == np.median(row["write_ms"]) and row["write_median_ms"] > 0
        assert row["integer_valued"] == (row["frame"] == "adc_counts")
        if row["compression"] == "NONE":
            # An uncompressed file holds every pixel plus the header and line offsets.
            assert row["size_bytes"] > row["raw_pixel_bytes"]


def test_noisy_floats_do_not_compress_and_adc_counts_do(result):
    ratio = {(r["frame"], r["compression"]): r["compression_ratio"] for r in result["rows"]}
    for name in ("ZIP", "PIZ"):
        assert ratio["noisy_float_e", name] < 1.1
        assert ratio["adc_counts", name] > 3.0


def test_report_files_round_trip(result, tmp_path):
    js, md = write_report(result, tmp_path, stem="exr-io-small")
    assert json.loads(js.read_text()) == json.loads(json.dumps(result))
    text = md.read_text()
    assert text == markdown_report(result)
    assert text.count("\n| ") == 2 + len(result["rows"])


def test_bad_arguments_raise(tmp_path):
    image = np.zeros((16, 16), np.float32)
    with pytest.raises(ValueError, match="repeats"):
        time_frame_io(image, {}, tmp_path / "f.exr", "ZIP", 0)
    with pytest.raises(ValueError, match="size_px"):
        FrameRecipe(size_px=8)
    with pytest.raises(ValueError, match="lossy"):
        run_benchmark(SMALL, ("DWAA",), repeats=1, folder=tmp_path)
    with pytest.raises(ValueError, match="rng"):
        benchmark_frames(SMALL, 0)
