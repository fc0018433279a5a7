"""Accuracy versus time of the spot model: sweep the numerics, measure against a converged reference.

For a fixed, seeded set of Seidel vectors (uniform in ``[-S_max, S_max]`` on all five terms, plus the
corners: each term alone at ``+-S_max`` and all five at ``+S_max``) and paraxial centres
``c + U(-h, h)`` px, every configuration ``(N, q, rule, dtype)`` of :class:`~simulator.optics.Numerics` is
compared with a float64 reference of much finer numerics, itself checked against a finer one still.

Error measures (all spots of the set, or the spots that pass the sampling check):

- ``centroid_err_px_max``: ``max_b |CoG_b - CoG_ref_b|`` with ``|.|`` the Euclidean norm of the (x, y)
  difference and the CoG taken over the whole window (x = column, y = row, pixel centres at integers);
  ``centroid_err_px_rms`` is the root mean square of the same norms.
- ``pixel_err_rel_max``: ``max_b max_pixels |I_b - I_ref_b| / max(I_ref_b)``.

Timing: the public call ``model(seidel, centres)`` (sampling check included) after a warm-up call (Dr.Jit
compiles its kernels and allocates on the first call), ``drjit.sync_thread()`` before each clock
reading, median of ``repeats`` calls; batched (``B = timing_batch`` spots per call) and single
(``B = 1``).  ``ms_per_spot_check`` is the numpy sampling check alone; ``ms_per_spot_kernel`` the
batched time less that check.  Matrix-multiply flops per spot, with ``Wq = window * q``:
``4 (2 N N Wq) + 4 (2 Wq N Wq)`` for the two transforms and ``2 W Wq Wq + 2 W Wq W`` for the binning.

The default numerics are the fastest configuration (by ``ms_per_spot_batched``) of the geometry without
a stop whose centroid error is at most ``target_centroid_px`` on every spot and that raises no sampling
error on any spot of the set (:data:`DEFAULT_RULE`).
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime
import logging
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmarks.harness import Timer, load_average, machine_record, time_calls
from benchmarks.spot_report import row_line as _row_line
from benchmarks.spot_report import write_outputs
from simulator import validate
from simulator.optics.numerics import Numerics
from simulator.optics.pupil import alias_energy_fraction, make_pupil_grid, seidel_coefficients
from simulator.optics.spot import SamplingError, SpotModel

__all__ = ["Geometry", "BenchmarkConfig", "quick_config", "spot_set", "centroids", "compare",
           "matmul_flops_per_spot", "run_benchmark", "write_outputs", "add_arguments", "run", "main",
           "DEFAULT_RULE", "ROW_KEYS"]

logger = logging.getLogger(__name__)

DEFAULT_RULE = ("fastest configuration by ms_per_spot_batched among the rows without a stop whose "
                "centroid_err_px_max <= target_centroid_px and whose status is 'ok' (no spot of the set "
                "raises a sampling error)")
ROW_KEYS = ("role", "status", "N", "q", "rule", "dtype", "backend", "stop", "n_spots", "n_alias_spots",
            "centroid_err_px_max", "centroid_err_px_rms", "pixel_err_rel_max", "ms_per_spot_batched",
            "ms_per_spot_check", "ms_per_spot_kernel", "ms_per_spot_single", "timing_batch",
            "matmul_flops_per_spot", "matmul_gflops_achieved", "matmul_gflops_kernel")


@dataclass(frozen=True)
class Geometry:
    """Optics of the benchmark's spots (see :class:`SpotModel`).

    Attributes
    ----------
    pixels_per_lambda_f_over_d : float, p.
    w0_over_r : float, Gaussian 1/e amplitude radius over the pupil radius.
    window : int, window size in pixels.
    stop : bool, hard stop at rho = 1.
    centre_px : float, nominal centre of the spots in window pixels (both axes).
    centre_halfwidth_px : float, centres are ``centre_px + U(-h, h)`` per axis.
    seidel_max_rad : float, Seidel coefficients are uniform in ``[-S_max, S_max]`` radians.
    """

    pixels_per_lambda_f_over_d: float = 1.5
    w0_over_r: float = 0.4
    window: int = 32
    stop: bool = False
    centre_px: float = 15.5
    centre_halfwidth_px: float = 5.0
    seidel_max_rad: float = 4.0 * math.pi

    def model(self, numerics: Numerics) -> SpotModel:
        return SpotModel(self.pixels_per_lambda_f_over_d, self.w0_over_r, self.window, self.stop, numerics)


@dataclass(frozen=True)
class BenchmarkConfig:
    """What the benchmark sweeps and how it measures; :func:`quick_config` gives a tiny one for tests."""

    geometry: Geometry = Geometry()
    stop_geometry: Geometry = Geometry(pixels_per_lambda_f_over_d=2.0, w0_over_r=0.5, stop=True)
    pupil_samples: tuple[int, ...] = (48, 64, 80, 96, 112, 128, 160)
    subpixel: tuple[int, ...] = (1, 2, 3, 4)
    rules: tuple[str, ...] = ("gauss-legendre", "midpoint")
    dtypes: tuple[str, ...] = ("float32", "float64")
    stop_pupil_samples: tuple[int, ...] = (48, 64, 80, 96, 128, 160, 192, 256)
    stop_subpixel: int = 3
    stop_rule: str = "gauss-legendre"
    stop_timing_batch: int = 256
    reference: Numerics = Numerics(pupil_samples=256, subpixel=6, dtype="float64", batch_size=128)
    finer: Numerics = Numerics(pupil_samples=320, subpixel=8, dtype="float64", batch_size=64,
                               tail_amplitude=1e-8)
    stop_reference: Numerics = Numerics(pupil_samples=512, subpixel=6, dtype="float64", batch_size=32)
    stop_finer: Numerics = Numerics(pupil_samples=640, subpixel=8, dtype="float64", batch_size=16)
    n_random: int = 200
    seed: int = 20240611
    timing_batch: int = 1024
    reference_timing_batch: int = 32
    naive_timing_batch: int = 32
    naive_grid: int = 500
    repeats: int = 3
    single_repeats: int = 5
    target_centroid_px: float = 1e-4
    matmul_square: int = 1024

    def __post_init__(self) -> None:
        for name in ("n_random", "timing_batch", "reference_timing_batch", "naive_timing_batch",
                     "stop_timing_batch", "stop_subpixel", "repeats", "single_repeats", "matmul_square"):
            validate.integer(name, getattr(self, name), 1)
        if self.geometry.stop:
            raise validate.fail("geometry.stop", "False (stop_geometry holds the stop)", self.geometry.stop)
        if not self.stop_geometry.stop:
            raise validate.fail("stop_geometry.stop", "True (geometry holds the open aperture)", self.stop_geometry.stop)
        validate.number("target_centroid_px", self.target_centroid_px, 0.0, low_open=True)


def quick_config(**overrides) -> BenchmarkConfig:
    """A configuration that runs in seconds: few spots, two N, two q, cheap references."""
    base = dict(pupil_samples=(64, 96), subpixel=(1, 3), stop_pupil_samples=(48, 96),
                reference=Numerics(pupil_samples=160, subpixel=4, dtype="float64"),
                finer=Numerics(pupil_samples=192, subpixel=5, dtype="float64", tail_amplitude=1e-8),
                stop_reference=Numerics(pupil_samples=192, subpixel=4, dtype="float64"),
                stop_finer=Numerics(pupil_samples=256, subpixel=5, dtype="float64"),
                n_random=6, timing_batch=8, stop_timing_batch=4, reference_timing_batch=4, naive_timing_batch=2, naive_grid=256,
                repeats=1, single_repeats=1, matmul_square=128)
    base.update(overrides)
    return BenchmarkConfig(**base)


# ---------------------------------------------------------------------------------------------------
def spot_set(geometry: Geometry, n_random: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Seidel vectors (B, 5) rad and centres (B, 2) px: ``n_random`` uniform draws, then the 11 corners.

    Corners: each term alone at ``+S_max`` and ``-S_max`` (10), all five at ``+S_max`` (1).  Every centre
    is ``centre_px + U(-h, h)`` on each axis.  ``B = n_random + 11``.
    """
    smax = geometry.seidel_max_rad
    random = rng.uniform(-smax, smax, (n_random, 5))
    corners = np.concatenate([np.diag(np.full(5, smax)), np.diag(np.full(5, -smax)), np.full((1, 5), smax)])
    seidel = np.concatenate([random, corners])
    centres = geometry.centre_px + rng.uniform(-geometry.centre_halfwidth_px, geometry.centre_halfwidth_px,
                                               (seidel.shape[0], 2))
    return seidel, centres


def centroids(windows: np.ndarray) -> np.ndarray:
    """Centre of gravity (B, 2) ``(x, y)`` in window pixels (x = column) of windows (B, H, W), float64."""
    w = np.asarray(windows, dtype=np.float64)
    total = w.sum(axis=(1, 2))
    x = (w.sum(axis=1) * np.arange(w.shape[2])).sum(axis=1) / total
    y = (w.sum(axis=2) * np.arange(w.shape[1])).sum(axis=1) / total
    return np.stack([x, y], axis=1)


def compare(windows: np.ndarray, reference: np.ndarray) -> dict[str, float]:
    """Centroid errors (px, Euclidean norm per spot) and the pixel error relative to each spot's peak."""
    d = np.linalg.norm(centroids(windows) - centroids(reference), axis=1)
    rel = np.abs(windows - reference).max(axis=(1, 2)) / reference.max(axis=(1, 2))
    return {"centroid_err_px_max": float(d.max()), "centroid_err_px_rms": float(np.sqrt(np.mean(d * d))),
            "pixel_err_rel_max": float(rel.max())}


def matmul_flops_per_spot(n: int, q: int, window: int) -> int:
    """Real matrix-multiply flops of one spot: the two transforms and the binning (phase map omitted)."""
    wq = window * q
    return 4 * (2 * n * n * wq) + 4 * (2 * wq * n * wq) + 2 * window * wq * wq + 2 * window * wq * window


# ---------------------------------------------------------------------------------------------------
def _sync() -> None:
    import drjit as dr

    dr.sync_thread()


def _median_time(fn, repeats: int, warmup: bool = True) -> float:
    """Median wall time (s) of ``fn()`` over ``repeats`` calls (Dr.Jit synchronised before each clock
    reading), after one warm-up call."""
    return time_calls(fn, repeats, warmup=int(warmup), sync=_sync).median_wall_s


def _cycle(arr: np.ndarray, n: int) -> np.ndarray:
    return arr[np.arange(n) % arr.shape[0]]


def _alias_mask(model: SpotModel, seidel: np.ndarray, centres: np.ndarray) -> np.ndarray:
    coeffs = seidel_coefficients(seidel, np.zeros(seidel.shape[0]))
    frac = alias_energy_fraction(model.grid, coeffs, centres, model.window, model.p)
    return frac > model.numerics.alias_tolerance


def _numerics_keys(nm: Numerics) -> dict:
    return {"N": nm.pupil_samples, "q": nm.subpixel, "rule": nm.subpixel_rule, "dtype": nm.dtype}


def _measure(geometry: Geometry, nm: Numerics, seidel, centres, reference, timing_batch: int,
             repeats: int, single_repeats: int, role: str, check_ms: dict) -> dict:
    """One row: errors against ``reference`` over the spots that pass the sampling check, and timings."""
    row = {"role": role, **_numerics_keys(nm), "backend": "drjit-llvm", "stop": geometry.stop,
           "n_spots": int(seidel.shape[0]), "timing_batch": timing_batch,
           "matmul_flops_per_spot": matmul_flops_per_spot(nm.pupil_samples, nm.subpixel, geometry.window)}
    empty = dict.fromkeys(("centroid_err_px_max", "centroid_err_px_rms", "pixel_err_rel_max",
                           "ms_per_spot_batched", "ms_per_spot_check", "ms_per_spot_kernel",
                           "ms_per_spot_single", "matmul_gflops_achieved", "matmul_gflops_kernel"))
    try:
        model = geometry.model(nm)
    except SamplingError as err:
        return {**row, "status": "alias_error", "n_alias_spots": row["n_spots"], **empty, "message": str(err)}
    bad = _alias_mask(model, seidel, centres)
    row["status"] = "alias_error" if bad.any() else "ok"
    row["n_alias_spots"] = int(bad.sum())
    if bad.any():
        # What the check protects against: the same numerics with the check off, on every spot.
        unchecked = geometry.model(dataclasses.replace(nm, alias_tolerance=1.0))
        row["alias_spot_indices"] = [int(i) for i in np.flatnonzero(bad)]
        row["all_spots_unchecked"] = compare(unchecked(seidel, centres), reference)
    good = ~bad
    if not good.any():
        return {**row, **empty, "message": "every spot of the set fails the sampling check"}
    s_ok, c_ok = seidel[good], centres[good]
    windows = model(s_ok, c_ok)
    errors = compare(windows, reference[good])
    s_t, c_t = _cycle(s_ok, timing_batch), _cycle(c_ok, timing_batch)
    batched = _median_time(lambda: model(s_t, c_t), repeats) / timing_batch
    single = _median_time(lambda: model(s_ok[:1], c_ok[:1]), single_repeats)
    key = (geometry, nm.pupil_samples, timing_batch)
    if key not in check_ms:
        check_ms[key] = _median_time(lambda: model.check_sampling(s_t, c_t), repeats) / timing_batch
    check = check_ms[key]
    flops = row["matmul_flops_per_spot"]
    kernel = batched - check
    return {**row, **errors, "ms_per_spot_batched": 1e3 * batched, "ms_per_spot_check": 1e3 * check,
            "ms_per_spot_kernel": 1e3 * kernel, "ms_per_spot_single": 1e3 * single,
            "matmul_gflops_achieved": flops / batched / 1e9,
            "matmul_gflops_kernel": flops / kernel / 1e9 if kernel > 0 else None}


def _reference_pair(geometry, ref_nm, finer_nm, seidel, centres, cfg, check_ms, log):
    """Reference windows and the rows of the reference (error 0) and of the finer check against it."""
    ref_model = geometry.model(ref_nm)
    if _alias_mask(ref_model, seidel, centres).any():
        raise SamplingError(f"the reference numerics {ref_nm} alias on the spot set; refine them")
    reference = ref_model(seidel, centres)
    log(f"reference {_numerics_keys(ref_nm)} stop={geometry.stop}")
    rows = []
    for role, nm in (("reference", ref_nm), ("finer", finer_nm)):
        row = _measure(geometry, nm, seidel, centres, reference, cfg.reference_timing_batch, 1, 1, role,
                       check_ms)
        row["tail_amplitude"] = nm.tail_amplitude
        rows.append(row)
    return reference, rows


def _gflops(fn, flops: float, repeats: int) -> float:
    return flops / _median_time(fn, repeats) / 1e9


def measure_matmul(n: int, wq: int, batch: int, square: int, repeats: int,
                   rng: np.random.Generator) -> dict:
    """GFLOP/s of ``dr.matmul`` and numpy ``@``, float32 and float64, on the algorithm's batched shape
    ``(batch, N, N) x (batch, Wq, N)^T`` and on ``square x square`` matrices."""
    from simulator.backend import drjit_llvm

    mod = drjit_llvm()
    import drjit as dr

    out: dict = {"batched_shape": [batch, n, n, wq], "square": square}
    for dtype, tensor in (("float32", mod.TensorXf), ("float64", mod.TensorXf64)):
        a = rng.standard_normal((batch, n, n)).astype(dtype)
        b = rng.standard_normal((batch, wq, n)).astype(dtype)
        sq = rng.standard_normal((square, square)).astype(dtype)
        a_t, b_t, sq_t = tensor(a), tensor(b), tensor(sq)
        f_batched = 2.0 * batch * n * n * wq
        f_square = 2.0 * square ** 3
        out[f"drjit_{dtype}_batched"] = _gflops(lambda: dr.eval(dr.matmul(a_t, b_t, Bt=True)), f_batched,
                                                repeats)
        out[f"drjit_{dtype}_square"] = _gflops(lambda: dr.eval(dr.matmul(sq_t, sq_t)), f_square, repeats)
        bt = np.ascontiguousarray(b.transpose(0, 2, 1))
        out[f"numpy_{dtype}_batched"] = _gflops(lambda: a @ bt, f_batched, repeats)
        out[f"numpy_{dtype}_square"] = _gflops(lambda: sq @ sq, f_square, repeats)
    return out


def _numpy_rows(geometry: Geometry, nm: Numerics, seidel, centres, reference, point_reference,
                cfg: BenchmarkConfig) -> tuple[dict, dict]:
    """Rows of the plain numpy MFT (at ``nm``) and of the paper's naive FFT, same keys as the sweep."""
    from simulator.optics.reference import mft_windows, naive_fft_windows

    g = geometry
    grid = make_pupil_grid(nm.pupil_samples, g.w0_over_r, g.stop, nm.tail_amplitude)

    def mft(s, c):
        return mft_windows(grid, g.pixels_per_lambda_f_over_d, s, c, g.window, nm.subpixel, nm.subpixel_rule)

    def naive(s, c):
        return naive_fft_windows(g.pixels_per_lambda_f_over_d, g.w0_over_r, s, c, g.window, cfg.naive_grid)

    rows = []
    for fn, keys, batch in ((mft, {**_numerics_keys(nm), "dtype": "float64", "backend": "numpy-mft"},
                             cfg.timing_batch),
                            (naive, {"N": cfg.naive_grid, "q": 1, "rule": "point", "dtype": "float64",
                                     "backend": "numpy-fft"}, cfg.naive_timing_batch)):
        windows = fn(seidel, centres)
        s_t, c_t = _cycle(seidel, batch), _cycle(centres, batch)
        batched = _median_time(lambda: fn(s_t, c_t), cfg.repeats, warmup=False) / batch
        single = _median_time(lambda: fn(seidel[:1], centres[:1]), cfg.single_repeats)
        flops = matmul_flops_per_spot(nm.pupil_samples, nm.subpixel, g.window) if keys["rule"] != "point" \
            else None
        row = {"role": "comparison", "status": "ok", **keys, "stop": g.stop, "n_spots": int(seidel.shape[0]),
               "n_alias_spots": 0, **compare(windows, reference), "ms_per_spot_batched": 1e3 * batched,
               "ms_per_spot_check": 0.0, "ms_per_spot_kernel": 1e3 * batched, "ms_per_spot_single": 1e3 * single,
               "timing_batch": batch, "matmul_flops_per_spot": flops,
               "matmul_gflops_achieved": flops / batched / 1e9 if flops else None,
               "matmul_gflops_kernel": flops / batched / 1e9 if flops else None}
        if keys["rule"] == "point":
            # The paper's FFT samples the intensity at pixel centres: its error against a point-sampled
            # reference isolates its numerics from the missing pixel integral.
            row["vs_point_sampled_reference"] = compare(windows, point_reference)
            m = cfg.naive_grid
            row["fft_flops_per_spot"] = 5.0 * m * m * math.log2(m * m)
        rows.append(row)
    return rows[0], rows[1]


# ---------------------------------------------------------------------------------------------------
def _machine() -> dict:
    """:func:`benchmarks.harness.machine_record` with Dr.Jit, plus this report's ``loadavg_start`` (the load
    average at the start), ``numpy_blas_threads_env`` and ``shared_note``."""
    record = machine_record(libraries=("drjit",), numpy_blas_threads_env=os.environ.get("OPENBLAS_NUM_THREADS"))
    load, cores = record["load_average_1_5_15"], record["cores"] or 1
    record["loadavg_start"] = load
    record["shared_note"] = ("load average above the core count: the machine was shared and the timings are "
                             "noisy") if load and load[0] > 0.75 * cores else ""
    return record


def _select_default(rows: list[dict], target: float) -> dict:
    ok = [r for r in rows if r["role"] == "sweep" and not r["stop"] and r["status"] == "ok"
          and r["centroid_err_px_max"] is not None and r["centroid_err_px_max"] <= target]
    if not ok:
        raise RuntimeError(f"no configuration reaches centroid error <= {target} px without aliasing")
    return min(ok, key=lambda r: r["ms_per_spot_batched"])


def run_benchmark(cfg: BenchmarkConfig, log=logger.info, command: str = "") -> dict:
    """Run the whole benchmark and return the result dictionary written by :func:`write_outputs`; each
    progress line goes to ``log`` (default: this module's logger, level INFO)."""
    from simulator.backend import drjit_llvm

    drjit_llvm()
    elapsed = Timer().start()
    machine = _machine()
    rng = np.random.default_rng(cfg.seed)
    seidel, centres = spot_set(cfg.geometry, cfg.n_random, rng)
    check_ms: dict = {}
    rows: list[dict] = []
    reference, ref_rows = _reference_pair(cfg.geometry, cfg.reference, cfg.finer, seidel, centres, cfg,
                                          check_ms, log)
    rows += ref_rows
    for n in cfg.pupil_samples:
        for q in cfg.subpixel:
            for rule in cfg.rules:
                for dtype in cfg.dtypes:
                    nm = Numerics(pupil_samples=n, subpixel=q, subpixel_rule=rule, dtype=dtype)
                    row = _measure(cfg.geometry, nm, seidel, centres, reference, cfg.timing_batch,
                                   cfg.repeats, cfg.single_repeats, "sweep", check_ms)
                    rows.append(row)
                    log(_row_line(row))
    default = _select_default(rows, cfg.target_centroid_px)
    dnm = Numerics(pupil_samples=default["N"], subpixel=default["q"], subpixel_rule=default["rule"],
                   dtype=default["dtype"])
    log(f"default: {_row_line(default)}")

    stop_ref, stop_ref_rows = _reference_pair(cfg.stop_geometry, cfg.stop_reference, cfg.stop_finer, seidel,
                                              centres, cfg, check_ms, log)
    rows += stop_ref_rows
    for n in cfg.stop_pupil_samples:
        for dtype in cfg.dtypes:
            nm = Numerics(pupil_samples=n, subpixel=cfg.stop_subpixel, subpixel_rule=cfg.stop_rule, dtype=dtype)
            row = _measure(cfg.stop_geometry, nm, seidel, centres, stop_ref, cfg.stop_timing_batch, cfg.repeats,
                           cfg.single_repeats, "sweep", check_ms)
            rows.append(row)
            log(_row_line(row))

    point_nm = dataclasses.replace(cfg.reference, subpixel=1, subpixel_rule="midpoint")
    point_ref = cfg.geometry.model(point_nm)(seidel, centres)
    numpy_mft, naive = _numpy_rows(cfg.geometry, dnm, seidel, centres, reference, point_ref, cfg)
    for name, row in (("numpy_mft", numpy_mft), ("naive_fft", naive)):
        row["speedup_of_default_batched"] = row["ms_per_spot_batched"] / default["ms_per_spot_batched"]
        row["speedup_of_default_single"] = row["ms_per_spot_single"] / default["ms_per_spot_single"]
        log(f"{name}: {_row_line(row)} speed-up of the default {row['speedup_of_default_batched']:.1f}x")

    mm = measure_matmul(dnm.pupil_samples, cfg.geometry.window * dnm.subpixel, min(cfg.timing_batch, 256),
                        cfg.matmul_square, cfg.repeats, rng)
    limit32 = max(mm["drjit_float32_batched"], mm["drjit_float32_square"])
    limit_same = max(mm[f"drjit_{dnm.dtype}_batched"], mm[f"drjit_{dnm.dtype}_square"])
    mm["drjit_float32_limit"] = limit32
    mm["default_achieved"] = default["matmul_gflops_achieved"]
    mm["default_kernel"] = default["matmul_gflops_kernel"]
    mm["ratio_default_to_drjit_float32_limit"] = default["matmul_gflops_achieved"] / limit32
    mm["ratio_default_kernel_to_drjit_float32_limit"] = (default["matmul_gflops_kernel"] or 0.0) / limit32
    mm["ratio_default_to_drjit_same_dtype_limit"] = default["matmul_gflops_achieved"] / limit_same
    log("matmul GFLOP/s: " + ", ".join(f"{k}={v:.1f}" for k, v in mm.items() if isinstance(v, float)))

    machine["loadavg_end"] = load_average()
    elapsed.stop()
    return {"schema": "doublespot.spot-accuracy-vs-time/1",
            "date_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "command": command, "seed": cfg.seed, "n_spots": int(seidel.shape[0]),
            "n_random": cfg.n_random, "n_corners": int(seidel.shape[0]) - cfg.n_random,
            "target_centroid_px": cfg.target_centroid_px, "default_rule": DEFAULT_RULE,
            "geometry": dataclasses.asdict(cfg.geometry), "stop_geometry": dataclasses.asdict(cfg.stop_geometry),
            "reference": {"numerics": dataclasses.asdict(cfg.reference),
                          "finer": dataclasses.asdict(cfg.finer),
                          "stop_numerics": dataclasses.asdict(cfg.stop_reference),
                          "stop_finer": dataclasses.asdict(cfg.stop_finer)},
            "default": default, "matmul_gflops": mm, "naive_fft": naive, "numpy_mft": numpy_mft,
            "machine": machine, "elapsed_s": elapsed.wall_s, "rows": rows}


# ---------------------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``scripts/bench_spot_accuracy.py``."""
    g = Geometry()
    parser.add_argument("--quick", action="store_true", help="tiny sweep for a smoke run (seconds)")
    parser.add_argument("--out", type=Path, default=Path("docs/benchmarks"), help="output folder")
    parser.add_argument("--seed", type=int, default=BenchmarkConfig.seed, help="seed of the spot set")
    parser.add_argument("--n-random", type=int, default=None, help="random Seidel vectors (default 200)")
    parser.add_argument("--p", type=float, default=g.pixels_per_lambda_f_over_d,
                        help="pixels per lambda f / D of the geometry without a stop")
    parser.add_argument("--w0-over-r", type=float, default=g.w0_over_r, help="w0 / R without a stop")
    parser.add_argument("--window", type=int, default=g.window, help="window size in pixels")
    parser.add_argument("--stop-p", type=float, default=2.0, help="pixels per lambda f / D with the stop")
    parser.add_argument("--stop-w0-over-r", type=float, default=0.5, help="w0 / R with the stop")
    parser.add_argument("--timing-batch", type=int, default=None, help="spots per batched call (1024)")
    parser.add_argument("--repeats", type=int, default=None, help="timed calls per configuration (3)")


def config_from_args(args: argparse.Namespace) -> BenchmarkConfig:
    centre = (args.window - 1) / 2.0
    geometry = Geometry(args.p, args.w0_over_r, args.window, False, centre_px=centre)
    stop = Geometry(args.stop_p, args.stop_w0_over_r, args.window, True, centre_px=centre)
    overrides = {k: v for k, v in (("n_random", args.n_random), ("timing_batch", args.timing_batch),
                                   ("repeats", args.repeats)) if v is not None}
    overrides.update(geometry=geometry, stop_geometry=stop, seed=args.seed)
    return quick_config(**overrides) if args.quick else BenchmarkConfig(**overrides)


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    argv = getattr(args, "argv", None)
    command = "python scripts/bench_spot_accuracy.py " + " ".join(sys.argv[1:] if argv is None else argv)
    result = run_benchmark(cfg, log=lambda s: print(s, flush=True), command=command.strip())
    for path in write_outputs(result, args.out):
        print(f"wrote {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    return run(args)
