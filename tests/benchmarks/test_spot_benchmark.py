"""The accuracy-versus-time benchmark in its quick mode: schema, and numbers that agree with each other.

One quick run (two N, two q, both rules and precisions, 17 spots, cheap references) is shared by the
tests; no assertion is made on absolute timings.
"""
import json
import math

import numpy as np
import pytest

from benchmarks import spot as bm

TOP_KEYS = ("default", "default_rule", "matmul_gflops", "naive_fft", "numpy_mft", "machine", "geometry",
            "stop_geometry", "seed", "command", "rows", "reference", "target_centroid_px")


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    cfg = bm.quick_config()
    res = bm.run_benchmark(cfg, log=lambda line: None, command="quick")
    out = tmp_path_factory.mktemp("bench")
    paths = bm.write_outputs(res, out)
    return cfg, json.loads(paths[0].read_text()), paths


def _rows(res, role="sweep", stop=None):
    return [r for r in res["rows"] if r["role"] == role and (stop is None or r["stop"] == stop)]


def _find(rows, **keys):
    hits = [r for r in rows if all(r[k] == v for k, v in keys.items())]
    assert len(hits) == 1, keys
    return hits[0]


def test_json_rows_and_top_level_carry_the_schema(result):
    _, res, _ = result
    for key in TOP_KEYS:
        assert key in res
    for row in res["rows"] + [res["naive_fft"], res["numpy_mft"]]:
        missing = [k for k in bm.ROW_KEYS if k not in row]
        assert not missing, (row["N"], row["q"], missing)
        assert row["status"] in ("ok", "alias_error")
    assert {r["backend"] for r in res["rows"]} == {"drjit-llvm"}
    assert res["naive_fft"]["backend"] == "numpy-fft" and res["numpy_mft"]["backend"] == "numpy-mft"
    for key in ("cpu_model", "cores", "drjit_threads", "loadavg_start", "loadavg_end"):
        assert key in res["machine"]


def test_every_configuration_is_recorded_including_aliasing_ones(result):
    cfg, res, _ = result
    sweep = _rows(res, stop=False)
    assert len(sweep) == len(cfg.pupil_samples) * len(cfg.subpixel) * len(cfg.rules) * len(cfg.dtypes)
    assert len(_rows(res, stop=True)) == len(cfg.stop_pupil_samples) * len(cfg.dtypes)
    for row in res["rows"]:
        assert (row["n_alias_spots"] > 0) == (row["status"] == "alias_error")
    # N = 64 cannot resolve the corner spots' phase gradient at p = 1.5, w0/R = 0.4; N = 96 can.
    assert all(r["status"] == "alias_error" for r in sweep if r["N"] == 64)
    assert all(r["status"] == "ok" for r in sweep if r["N"] == 96)


def test_reference_reproduces_itself_and_agrees_with_finer_numerics(result):
    _, res, _ = result
    for ref in _rows(res, role="reference"):
        assert ref["centroid_err_px_max"] < 1e-12 and ref["pixel_err_rel_max"] < 1e-12
    finer = _find(_rows(res, role="finer"), stop=False)
    # The untruncated Gaussian converges exponentially: the quick reference is already within 1e-6 px.
    assert finer["centroid_err_px_max"] < 1e-6
    assert finer["pixel_err_rel_max"] < 1e-5


def test_errors_shrink_with_q_and_with_n(result):
    _, res, _ = result
    main = _rows(res, stop=False)
    for rule in ("gauss-legendre", "midpoint"):
        q1 = _find(main, N=96, q=1, rule=rule, dtype="float64")
        q3 = _find(main, N=96, q=3, rule=rule, dtype="float64")
        assert q3["pixel_err_rel_max"] < q1["pixel_err_rel_max"] / 5
        assert q3["centroid_err_px_max"] < q1["centroid_err_px_max"]
    stop = _rows(res, stop=True)
    for dtype in ("float32", "float64"):
        coarse = _find(stop, N=48, dtype=dtype)
        fine = _find(stop, N=96, dtype=dtype)
        assert fine["centroid_err_px_max"] < coarse["centroid_err_px_max"] / 2
        assert fine["pixel_err_rel_max"] < coarse["pixel_err_rel_max"] / 2


def test_gauss_legendre_nodes_beat_the_midpoint_grid(result):
    _, res, _ = result
    main = _rows(res, stop=False)
    gl = _find(main, N=96, q=3, rule="gauss-legendre", dtype="float64")
    mid = _find(main, N=96, q=3, rule="midpoint", dtype="float64")
    assert gl["pixel_err_rel_max"] < mid["pixel_err_rel_max"] / 20
    assert gl["centroid_err_px_max"] < mid["centroid_err_px_max"] / 10


def test_float32_stays_within_its_rounding_of_float64(result):
    _, res, _ = result
    for r32 in (r for r in _rows(res) if r["dtype"] == "float32" and r["centroid_err_px_max"] is not None):
        r64 = _find(_rows(res, stop=r32["stop"]), N=r32["N"], q=r32["q"], rule=r32["rule"], dtype="float64")
        assert abs(r32["centroid_err_px_max"] - r64["centroid_err_px_max"]) < 1e-5
        assert abs(r32["pixel_err_rel_max"] - r64["pixel_err_rel_max"]) < 1e-4


def test_default_is_the_fastest_row_meeting_the_rule(result):
    _, res, _ = result
    d = res["default"]
    target = res["target_centroid_px"]
    assert d["status"] == "ok" and not d["stop"] and d["centroid_err_px_max"] <= target
    eligible = [r for r in _rows(res, stop=False) if r["status"] == "ok" and r["centroid_err_px_max"] <= target]
    assert d in eligible
    assert d["ms_per_spot_batched"] == min(r["ms_per_spot_batched"] for r in eligible)


def test_derived_numbers_follow_from_the_measured_ones(result):
    _, res, _ = result
    assert bm.matmul_flops_per_spot(96, 2, 32) == 4 * 2 * 96 * 96 * 64 + 4 * 2 * 64 * 96 * 64 \
        + 2 * 32 * 64 * 64 + 2 * 32 * 64 * 32
    for r in res["rows"]:
        if r["ms_per_spot_batched"] is None:
            continue
        assert r["matmul_flops_per_spot"] == bm.matmul_flops_per_spot(r["N"], r["q"], 32)
        assert math.isclose(r["matmul_gflops_achieved"], r["matmul_flops_per_spot"] / r["ms_per_spot_batched"] / 1e6)
        assert math.isclose(r["ms_per_spot_kernel"], r["ms_per_spot_batched"] - r["ms_per_spot_check"], abs_tol=1e-12)
        assert r["centroid_err_px_rms"] <= r["centroid_err_px_max"] * (1 + 1e-12)
    d, mm = res["default"], res["matmul_gflops"]
    for key in ("naive_fft", "numpy_mft"):
        assert math.isclose(res[key]["speedup_of_default_batched"],
                            res[key]["ms_per_spot_batched"] / d["ms_per_spot_batched"])
    assert math.isclose(mm["ratio_default_to_drjit_float32_limit"],
                        d["matmul_gflops_achieved"] / max(mm["drjit_float32_batched"], mm["drjit_float32_square"]))


def test_numpy_mft_matches_the_drjit_row_at_the_default_numerics(result):
    _, res, _ = result
    d, npm = res["default"], res["numpy_mft"]
    assert (npm["N"], npm["q"], npm["rule"]) == (d["N"], d["q"], d["rule"])
    # Two implementations of one transform: their errors against the reference agree to float32 rounding.
    assert abs(npm["centroid_err_px_max"] - d["centroid_err_px_max"]) < 1e-5
    assert abs(npm["pixel_err_rel_max"] - d["pixel_err_rel_max"]) < 1e-4


def test_naive_fft_agrees_with_a_point_sampled_reference(result):
    _, res, _ = result
    naive = res["naive_fft"]
    # The paper's FFT point-samples the intensity: it matches the model sampled at pixel centres to
    # 1e-6 px, and misses the pixel integral by far more than that.
    assert naive["vs_point_sampled_reference"]["centroid_err_px_max"] < 1e-6
    assert naive["centroid_err_px_max"] > 100 * naive["vs_point_sampled_reference"]["centroid_err_px_max"]


def test_markdown_has_one_table_line_per_row_and_the_plot_is_a_png(result):
    _, res, paths = result
    md = paths[1].read_text()
    body = [line for line in md.splitlines() if line.startswith("| ") and not line.startswith(("| N |", "| role |"))]
    assert len(body) == len(res["rows"])
    assert paths[2].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_spot_set_is_seeded_and_holds_the_corners():
    g = bm.Geometry()
    s1, c1 = bm.spot_set(g, 5, np.random.default_rng(3))
    s2, c2 = bm.spot_set(g, 5, np.random.default_rng(3))
    assert s1.tobytes() == s2.tobytes() and c1.tobytes() == c2.tobytes()
    smax = 4 * np.pi
    assert s1.shape == (16, 5) and np.all(np.abs(s1) <= smax)
    np.testing.assert_array_equal(s1[5:10], np.diag(np.full(5, smax)))
    np.testing.assert_array_equal(s1[10:15], np.diag(np.full(5, -smax)))
    np.testing.assert_array_equal(s1[15], np.full(5, smax))
    assert np.all(np.abs(c1 - 15.5) <= 5.0)


def test_centroids_use_x_column_y_row():
    w = np.zeros((1, 8, 8))
    w[0, 5, 3] = 2.0
    w[0, 5, 5] = 2.0
    np.testing.assert_allclose(bm.centroids(w), [[4.0, 5.0]], atol=1e-15)


def test_config_rejects_bad_counts():
    with pytest.raises(ValueError, match="n_random"):
        bm.BenchmarkConfig(n_random=0)
    with pytest.raises(ValueError, match="stop"):
        bm.BenchmarkConfig(stop_geometry=bm.Geometry(stop=False))
