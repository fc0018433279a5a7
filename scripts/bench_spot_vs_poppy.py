#!/usr/bin/env python
"""The spot model against poppy's matrix Fourier transform: time per spot at a given centroid accuracy.

Both compute the same physics from the same sampled pupil field (the data set's optics, p = 1.5,
w0/R = 0.4, no stop, Seidel uniform in +-4 pi at random azimuths, 32 x 32 windows, paraxial points within
half a pixel of the window centre): doublespot's ``SpotModel`` (Dr.Jit, batched, 2 x 2 Gauss-Legendre
nodes per pixel, float32) at N = 128 pupil samples, at its default numerics (N = 96, the data set's) and
with ``pupil_samples="auto"`` (the smallest grid of the ladder that passes its alias check for these
spots), at the default alias tolerance (1e-6) and at ``AUTO_TOLERANCE`` (1e-5, enough for 1e-4 px); the
same transform with one kernel shared by the batch (``estimator.forward.ShiftForward``,
numpy complex64, its set-up counted); and ``poppy.matrixDFT.matrix_dft`` (1.1.x, one spot per call,
numpy float64 and complex128) at N = 128 (the configuration the project's target names), N = 96 and 64, on
``q x q`` sub-samples per pixel averaged to pixels, with the pupil field ``A exp(i Phi)`` built in numpy
per spot (its cost counted: poppy's user builds it too). The report gives the ratio against poppy at
N = 128 and, like for like, against poppy on the same pupil grid. The
accuracy of each is its centroid's distance from that of a reference (``SpotModel`` with 256 pupil
samples, 8 x 8 nodes, float64) of the same spot, and its largest pixel error over the peak. poppy's
transform uses ``exp(+i ...)``; it is given the conjugate field, whose intensity is the same image.

    python scripts/bench_spot_vs_poppy.py [--n 128] [--seed 0] [--q 2,4,6,8] [--out docs/benchmarks/spot-vs-poppy]

poppy is an optional benchmark dependency (``pip install "poppy>=1.1,<1.2"``); without it the command
says so and exits 2. Timing runs in interleaved rounds (``ROUNDS``): every row in turn, the fastest of
``CALLS`` calls in a row, its time the median over the rounds, each ratio the median of the per-round
ratios with their range. Writes ``OUT.json`` and ``OUT.md`` with the machine record (CPU, cores, load
average before and after): the ratio of the times, measured in one process, is the figure to keep.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.harness import Timer, load_average, machine_record, write_report  # noqa: E402
from simulator.optics import Numerics, SpotModel  # noqa: E402
from simulator.optics.pupil import make_pupil_grid, seidel_coefficients  # noqa: E402

P, W0, WINDOW = 1.5, 0.4, 32
POPPY_N = (128, 96, 64)
AUTO_TOLERANCE = 1e-5
"""Alias tolerance of the second ``pupil_samples="auto"`` row: the aliasing error of a fraction ``f`` is
about ``window / 2 * f`` px at most (``Numerics.alias_tolerance``), so 1e-5 keeps it below the target's
1e-4 px where the default 1e-6 aims at 2e-5 px; the row's centroid error is measured like every other."""
ROUNDS = 7
"""Timing rounds: each round times every row once, in turn, so the machine's drift (this VM's speed moves
by up to 1.5x within a run) falls on every row alike; a row's time is its median over the rounds, and each
ratio is the median of the per-round ratios, with their range."""
CALLS = 2
"""Calls of a row in a row within a round; the round's time is the fastest (the first call after another
row's work can run cold: the spot model's first batch after poppy's took up to twice its time)."""


def centroids(images: np.ndarray) -> np.ndarray:
    """(B, 2) intensity centroids (x, y) in window px."""
    total = images.sum(axis=(1, 2))
    ar = np.arange(images.shape[-1], dtype=np.float64)
    return np.stack([(images.sum(axis=1) * ar).sum(axis=1) / total, (images.sum(axis=2) * ar).sum(axis=1) / total],
                    axis=1)


def poppy_windows(matrix_dft, seidel: np.ndarray, azimuth: np.ndarray, centres: np.ndarray, q: int,
                  n: int) -> np.ndarray:
    """One spot per ``matrix_dft`` call on an ``n``-sample pupil grid and ``q x q`` sub-samples per pixel,
    averaged to pixels (midpoint rule)."""
    grid = make_pupil_grid(n, W0, False, Numerics().tail_amplitude)
    basis = grid.basis.reshape(8, n * n)
    coeffs = seidel_coefficients(seidel, azimuth)
    extent = grid.extent
    npix = WINDOW * q
    nlam_d = WINDOW * extent / P            # the window's width in lambda / D of the pupil array
    out = np.empty((seidel.shape[0], WINDOW, WINDOW))
    for k in range(seidel.shape[0]):
        field = grid.amplitude * np.exp(1j * (coeffs[k] @ basis).reshape(n, n))
        # ADJUSTABLE centring: the optical axis sits at the array centre plus the offset (sub-samples).
        offset = ((centres[k, 1] - (WINDOW - 1) / 2.0) * q, (centres[k, 0] - (WINDOW - 1) / 2.0) * q)
        u = matrix_dft(np.conj(field), nlam_d, npix, offset=offset, centering="ADJUSTABLE")
        out[k] = (np.abs(u) ** 2).reshape(WINDOW, q, WINDOW, q).mean(axis=(1, 3))
    return out


def run(n: int, seed: int, qs: list[int]) -> dict:
    from poppy.matrixDFT import matrix_dft

    rng = np.random.default_rng(seed)
    seidel = rng.uniform(-4 * math.pi, 4 * math.pi, (n, 5))
    azimuth = rng.uniform(-math.pi, math.pi, n)
    centres = (WINDOW - 1) / 2.0 + rng.uniform(-0.5, 0.5, (n, 2))
    reference = SpotModel(P, W0, numerics=Numerics(pupil_samples=256, subpixel=8, dtype="float64",
                                                   alias_tolerance=1e-4))(seidel, centres, azimuth)
    ref_c = centroids(reference)
    ref_peak = reference.max(axis=(1, 2))

    def accuracy(images: np.ndarray) -> dict:
        err = np.linalg.norm(centroids(images) - ref_c, axis=1)
        scale = images.sum(axis=(1, 2)) / reference.sum(axis=(1, 2))     # poppy's normalisation differs
        pix = np.abs(images / scale[:, None, None] - reference).max(axis=(1, 2)) / ref_peak
        return {"centroid_err_max_px": float(err.max()), "centroid_err_rms_px": float(np.sqrt((err ** 2).mean())),
                "pixel_err_max_over_peak": float(pix.max())}

    def model_row(numerics: Numerics):
        model = SpotModel(P, W0, numerics=numerics)
        return model, lambda: model(seidel, centres, azimuth)

    # N 128 at the tolerance the reference needs; the default numerics (N 96, tolerance 1e-6) and "auto",
    # at the default alias tolerance and at the one that suffices for the target's 1e-4 px (AUTO_TOLERANCE).
    model, f128 = model_row(Numerics(pupil_samples=128, alias_tolerance=1e-4))
    _, f_default = model_row(Numerics())
    auto_model, f_auto = model_row(Numerics(pupil_samples="auto"))
    f_auto()                                                              # let "auto" choose before naming it
    loose_model, f_loose = model_row(Numerics(pupil_samples="auto", alias_tolerance=AUTO_TOLERANCE))
    f_loose()
    loose = f"pupil_samples='auto', alias_tolerance {AUTO_TOLERANCE:g} -> N {loose_model.pupil_samples}"
    # The same transform with the kernel shared by the batch (the MLE's exact reference forward model).
    from estimator.forward import ShiftForward

    idx = np.arange(n)
    runs = {
        "doublespot SpotModel (N 128, 2x2 Gauss-Legendre, float32, batched)": ({"pupil_samples": 128}, f128),
        "doublespot SpotModel (default numerics: N 96, 2x2 Gauss-Legendre, float32, batched)":
            ({"pupil_samples": 96}, f_default),
        f"doublespot SpotModel (pupil_samples='auto' -> N {auto_model.pupil_samples}, float32, batched)":
            ({"pupil_samples": auto_model.pupil_samples,
              "label": f"pupil_samples='auto' -> N {auto_model.pupil_samples}"}, f_auto),
        f"doublespot SpotModel ({loose}, float32, batched)":
            ({"pupil_samples": loose_model.pupil_samples, "label": loose}, f_loose),
        "doublespot ShiftForward (N 128, the same MFT, kernel shared by the batch, float32)":
            ({"pupil_samples": 128}, lambda: ShiftForward(model, seidel, azimuth).value(idx, centres)),
    }
    for pn in POPPY_N:
        for q in qs:
            runs[f"poppy matrix_dft (N {pn}, {q}x{q} sub-samples, float64, one spot per call)"] = (
                {"poppy": True, "pupil_samples": pn, "q": q},
                lambda pn=pn, q=q: poppy_windows(matrix_dft, seidel, azimuth, centres, q, pn))
    images = {name: fn() for name, (_, fn) in runs.items()}               # compile / warm up every row
    seconds = {name: [] for name in runs}
    for _ in range(ROUNDS):                                               # interleaved: drift hits every row
        for name, (_, fn) in runs.items():
            best = math.inf
            for _ in range(CALLS):                                        # the first call after another row's
                with Timer() as clock:                                    # can be cold (measured: 2x at N 128)
                    fn()
                best = min(best, clock.wall_s)
            seconds[name].append(best)
    rows = {name: {**meta, "us_per_spot": float(np.median(seconds[name])) * 1e6 / n,
                   "us_per_spot_rounds": [1e6 * t / n for t in seconds[name]], **accuracy(images[name])}
            for name, (meta, _) in runs.items()}
    return {"n": n, "seed": seed, "rounds": ROUNDS, "calls": CALLS, "rows": rows}


def ratio(slow: dict, fast: dict) -> tuple[float, float, float]:
    """Median, lowest and highest of the per-round time ratios ``slow / fast`` (rows timed in the same
    rounds); rows without rounds give their single ratio three times."""
    a = slow.get("us_per_spot_rounds", [slow["us_per_spot"]])
    b = fast.get("us_per_spot_rounds", [fast["us_per_spot"]])
    r = np.asarray(a) / np.asarray(b) if len(a) == len(b) else np.asarray([slow["us_per_spot"] / fast["us_per_spot"]])
    return float(np.median(r)), float(r.min()), float(r.max())


def _ratio_text(slow: dict, fast: dict) -> str:
    mid, lo, hi = ratio(slow, fast)
    return f"{mid:.1f} x" if lo == hi else f"{mid:.1f} x [{lo:.1f}-{hi:.1f}]"


def summary_lines(rows: dict, limit_px: float = 1e-4) -> list[str]:
    """The ratios at ``<= limit_px`` centroid error: poppy's fastest at N 128 (the target's configuration)
    and on each grid against the spot model's rows on the same grid (medians of the per-round ratios)."""
    ours = {k: r for k, r in rows.items() if not r.get("poppy") and k.startswith("doublespot SpotModel")}
    good = {k: r for k, r in rows.items() if r.get("poppy") and r["centroid_err_max_px"] <= limit_px}
    ours_ok = {k: r for k, r in ours.items() if r["centroid_err_max_px"] <= limit_px}
    if not ours_ok:
        return [f"No doublespot row reaches <= {limit_px:g} px centroid error; see the table."]
    fastest_key = min(ours_ok, key=lambda k: ours_ok[k]["us_per_spot"])
    fastest = ours_ok[fastest_key]
    label = fastest.get("label") or fastest_key.split("(")[1].split(",")[0]
    out = []
    grids = [pn for pn in POPPY_N if any(r.get("poppy") and r["pupil_samples"] == pn for r in rows.values())]
    for pn in grids:                                                      # the grids the report timed poppy on
        theirs = [r for r in good.values() if r["pupil_samples"] == pn]
        if not theirs:
            out.append(f"- poppy at N {pn}: no sub-sampling here reaches <= {limit_px:g} px.")
            continue
        best = min(theirs, key=lambda r: r["us_per_spot"])
        same = [r for r in ours_ok.values() if r["pupil_samples"] == pn]
        line = (f"- poppy at N {pn}, its fastest at <= {limit_px:g} px ({best['q']}x{best['q']}, "
                f"{best['us_per_spot']:.0f} us): {_ratio_text(best, fastest)} the spot "
                f"model's fastest ({label})")
        if same:
            line += f", {_ratio_text(best, min(same, key=lambda r: r['us_per_spot']))} the spot model on the same grid"
        out.append(line + ".")
    return [f"At <= {limit_px:g} px centroid error (times per spot in the same process):"] + out


def format_markdown(report: dict) -> str:
    m = report["machine"]
    ours_key = next(iter(report["rows"]))
    ours = report["rows"][ours_key]
    lines = [f"# The spot model against poppy's matrix Fourier transform ({report['n']} spots, seed {report['seed']})", "",
             f"Machine: {m.get('cpu_model')}, {m.get('cores')} cores, load average before {report['load_before']} "
             f"and after {report['load_after']}; poppy {report.get('poppy_version')}. Command: `{report['command']}`", "",
             "Centroid error: distance from the centroid of a reference (`SpotModel`, 256 pupil samples, 8x8 nodes, "
             "float64) of the same spot; pixel error: largest over the reference's peak, after matching the total. "
             f"Time: {report.get('rounds', ROUNDS)} interleaved rounds, each timing every row in turn, the fastest of "
             f"{report.get('calls', CALLS)} calls in a row (the machine's speed drifts within a run, and a first call after "
             "another row's can run cold); a row's time is its median over the rounds, a ratio the median of the "
             "per-round ratios [their range].", "",
             "| method | us per spot | x SpotModel N 128's time | centroid error max / rms px | pixel error / peak |",
             "|---|---|---|---|---|"]
    for name, r in report["rows"].items():
        lines.append(f"| {name} | {r['us_per_spot']:.1f} | {r['us_per_spot'] / ours['us_per_spot']:.1f} | "
                     f"{r['centroid_err_max_px']:.1e} / {r['centroid_err_rms_px']:.1e} | {r['pixel_err_max_over_peak']:.1e} |")
    lines += [""] + summary_lines(report["rows"])
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=128, help="spots (default 128)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--q", default="2,4,6,8", help="poppy's sub-samples per pixel and axis, comma-separated")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks" / "spot-vs-poppy"))
    args = ap.parse_args(argv)
    try:
        qs = [int(v) for v in args.q.split(",") if v]
    except ValueError:
        qs = []
    if not qs or min(qs) < 1 or max(qs) > 32:
        print(f"--q {args.q}: must be comma-separated integers in [1, 32]", file=sys.stderr)
        return 2
    if not 2 <= args.n <= 100_000:
        print(f"--n {args.n}: must be in [2, 100000]", file=sys.stderr)
        return 2
    try:
        import poppy
    except ImportError:
        print('poppy is not installed: pip install "poppy>=1.1,<1.2" (an optional benchmark dependency)', file=sys.stderr)
        return 2
    machine = machine_record(libraries=("drjit",))
    report = {"machine": machine, "load_before": machine["load_average_1_5_15"], "poppy_version": poppy.__version__,
              "command": " ".join(["python scripts/bench_spot_vs_poppy.py"] + list(argv if argv is not None else sys.argv[1:]))}
    report.update(run(args.n, args.seed, qs))
    report["load_after"] = load_average()
    out = Path(args.out).with_suffix("")
    write_report(out.parent, out.name, report, format_markdown(report), indent=1, default=str)
    print(format_markdown(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
