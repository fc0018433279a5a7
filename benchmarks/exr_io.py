"""EXR frame cost: write and read time and file size of full frames per lossless compression.

Two kinds of frame are timed, both drawn from one expected image (a uniform background and two
Gaussian spots) with an explicit, seeded generator:

``noisy_float_e``
    photo-electrons after shot and read noise, non-integer float32 (the output of a scene without a
    gain/ADC stage);
``adc_counts``
    the same charge after full well, gain, offset and an ``adc_bits`` ADC: integer codes stored as
    float32 (exact up to 2**24).

``write`` is :func:`simulator.io.write_frame` (encoding, fsync and atomic rename into the timing folder),
``read`` is :func:`simulator.io.read_frame`; each figure is the median of ``repeats`` runs. Every read is
checked bit for bit against the written pixels. Sizes are bytes on disk; the compression ratio is the raw
float32 pixel bytes (``4 H W``) over the file size. OpenEXR's global thread count is recorded (0: the
calling thread does all the work).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.harness import Timer, machine_record
from benchmarks.harness import write_report as _write_report
from simulator import validate
from simulator.detector import Adc, DetectorNoise, FullWell, Gain, ReadNoise, ShotNoise
from simulator.io.exr import compression_name, read_frame, write_frame

__all__ = [
    "FRAME_KINDS",
    "FrameRecipe",
    "benchmark_frames",
    "machine_info",
    "time_frame_io",
    "run_benchmark",
    "markdown_report",
    "write_report",
    "main",
]

FRAME_KINDS = ("noisy_float_e", "adc_counts")


@dataclasses.dataclass(frozen=True)
class FrameRecipe:
    """The benchmark frames' physics (defaults follow ``scenes/wedge-49px.toml``).

    Attributes
    ----------
    size_px : int
        Frame side in pixels (square frames, ``>= 16``).
    background_e : float
        Expected background per pixel, e-.
    read_noise_e : float
        Read noise, e- rms.
    spot_signal_e : float
        Total photo-electrons of each of the two spots.
    spot_sigma_px : float
        Gaussian sigma of the spots, px.
    full_well_e : float
        Full-well capacity, e- (ADC frames only).
    gain_e_per_adu : float
        Conversion gain, e- per ADU (ADC frames only).
    offset_adu : float
        Bias level, ADU (ADC frames only).
    adc_bits : int
        ADC bit depth (ADC frames only).
    """

    size_px: int = 2048
    background_e: float = 20.0
    read_noise_e: float = 5.0
    spot_signal_e: float = 2.0e5
    spot_sigma_px: float = 2.0
    full_well_e: float = 20000.0
    gain_e_per_adu: float = 5.0
    offset_adu: float = 100.0
    adc_bits: int = 12

    def __post_init__(self) -> None:
        validate.integer("size_px", self.size_px, 16)
        for name in ("background_e", "read_noise_e", "spot_signal_e"):
            validate.number(name, getattr(self, name), 0.0)
        validate.number("spot_sigma_px", self.spot_sigma_px, 0.0, self.size_px / 8, low_open=True, high_open=True)


def _spot_positions(recipe: FrameRecipe) -> list[tuple[float, float]]:
    """Frame-pixel ``(x, y)`` of the two spots, float64."""
    n = recipe.size_px
    return [(0.3 * n + 0.25, 0.4 * n - 0.35), (0.6 * n + 0.25, 0.55 * n - 0.35)]


def _truth(recipe: FrameRecipe, seed: int) -> dict[str, Any]:
    """A frame truth of the :mod:`simulator.io.truth` schema, so the header is as large as a real one's."""
    spots = [{"path": path, "position_px": list(xy), "seidel_rad": [0.0] * 5, "power": 1.0}
             for path, xy in zip(("front", "rear"), _spot_positions(recipe))]
    return {"scene_hash": "exr-io-benchmark", "seed": int(seed), "frame_index": 0, "spots": spots}


def _expected_image(recipe: FrameRecipe) -> np.ndarray:
    """Expected e- per pixel ``[row, col]``: background plus two Gaussian spots."""
    n = recipe.size_px
    image = np.full((n, n), recipe.background_e, dtype=np.float64)
    coords = np.arange(n, dtype=np.float64)
    for x0, y0 in _spot_positions(recipe):
        gx = np.exp(-0.5 * ((coords - x0) / recipe.spot_sigma_px) ** 2)
        gy = np.exp(-0.5 * ((coords - y0) / recipe.spot_sigma_px) ** 2)
        image += recipe.spot_signal_e / (2 * np.pi * recipe.spot_sigma_px**2) * np.outer(gy, gx)
    return image


def benchmark_frames(recipe: FrameRecipe, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """The two frame kinds of :data:`FRAME_KINDS` as float32 ``[row, col]`` arrays.

    Both come from one expected image; ``noisy_float_e`` draws shot and read noise (e-), ``adc_counts``
    draws its own shot and read noise and converts to ADC codes (ADU). ``rng`` is used in that order.
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng: {rng!r} must be a numpy.random.Generator")
    expected = _expected_image(recipe)
    electrons = DetectorNoise(shot=ShotNoise(), read=ReadNoise(recipe.read_noise_e))
    adc = DetectorNoise(shot=ShotNoise(), full_well=FullWell(recipe.full_well_e),
                        read=ReadNoise(recipe.read_noise_e),
                        gain=Gain(recipe.gain_e_per_adu, recipe.offset_adu), adc=Adc(recipe.adc_bits))
    return {"noisy_float_e": electrons(expected, rng, dtype=np.float32),
            "adc_counts": adc(expected, rng, dtype=np.float32)}


def machine_info(folder: str | os.PathLike) -> dict[str, Any]:
    """:func:`benchmarks.harness.machine_record` with OpenEXR, plus the file system of ``folder`` and
    OpenEXR's global thread count."""
    import OpenEXR

    return machine_record(libraries=("openexr",), file_system=_file_system(folder),
                          openexr_global_threads=OpenEXR.global_thread_count())


def _file_system(folder: str | os.PathLike) -> str:
    """Type of the file system holding ``folder`` (longest mount point in /proc/mounts), or "unknown"."""
    target, best, kind = os.path.realpath(folder), "", "unknown"
    try:
        for line in Path("/proc/mounts").read_text().splitlines():
            parts = line.split()
            mount = parts[1]
            inside = target == mount or target.startswith(mount.rstrip("/") + "/")
            if len(parts) > 2 and inside and len(mount) > len(best):
                best, kind = mount, parts[2]
    except OSError:
        pass
    return kind


def time_frame_io(image: np.ndarray, truth: dict[str, Any], path: str | os.PathLike, compression: str,
                  repeats: int) -> dict[str, Any]:
    """Write and read one frame ``repeats`` times; times in ms, sizes in bytes.

    Raises
    ------
    ValueError
        If ``repeats < 1``.
    RuntimeError
        If a read does not give back the written pixels bit for bit.
    """
    repeats = validate.integer("repeats", repeats, 1)
    write_ms, read_ms = [], []
    for _ in range(repeats):
        with Timer() as write:
            write_frame(path, image, truth, compression=compression)
        with Timer() as read:
            pixels, _ = read_frame(path)
        if not np.array_equal(pixels.view(np.uint32), np.asarray(image, np.float32).view(np.uint32)):
            raise RuntimeError(f"{compression}: the pixels read back differ from those written")
        write_ms.append(write.wall_s * 1e3)
        read_ms.append(read.wall_s * 1e3)
    size = os.path.getsize(path)
    raw = 4 * image.size
    return {"compression": compression, "repeats": int(repeats),
            "write_ms": write_ms, "read_ms": read_ms,
            "write_median_ms": float(np.median(write_ms)), "read_median_ms": float(np.median(read_ms)),
            "size_bytes": size, "raw_pixel_bytes": raw, "compression_ratio": raw / size}


def run_benchmark(recipe: FrameRecipe = FrameRecipe(), compressions: Sequence[str] = ("ZIP", "PIZ", "NONE"),
                  repeats: int = 5, seed: int = 0, folder: str | os.PathLike | None = None) -> dict[str, Any]:
    """Time every frame kind with every compression; JSON-serialisable result.

    Parameters
    ----------
    recipe
        The frames' physics and size.
    compressions
        Lossless OpenEXR compressions (see :data:`simulator.io.LOSSLESS_COMPRESSIONS`).
    repeats
        Runs per case; the reported figures are medians.
    seed
        Seed of ``numpy.random.default_rng`` that draws the frames.
    folder
        Where the timed files are written (a temporary folder inside it, removed afterwards); default
        the system's temporary folder. Its file system is recorded.
    """
    names = [compression_name(c) for c in compressions]
    if not names:
        raise ValueError("compressions: must name at least one compression")
    frames = benchmark_frames(recipe, np.random.default_rng(seed))
    truth = _truth(recipe, seed)
    with tempfile.TemporaryDirectory(prefix="bench_exr_", dir=folder) as tmp:
        result: dict[str, Any] = {"recipe": dataclasses.asdict(recipe), "seed": seed, "repeats": int(repeats),
                                  "machine_before": machine_info(tmp)}
        rows = []
        for kind, image in frames.items():
            for name in names:
                row = time_frame_io(image, truth, Path(tmp) / f"{kind}_{name}.exr", name, repeats)
                rows.append({"frame": kind, "integer_valued": bool(np.all(image == np.rint(image))), **row})
        result["rows"] = rows
        result["machine_after"] = machine_info(tmp)
    return result


_LABELS = {"noisy_float_e": "noisy photo-electrons (non-integer float32)",
           "adc_counts": "ADC counts stored as float32"}


def _ms(value: float) -> str:
    return f"{value:.1f}" if value < 100 else f"{value:.0f}"


def markdown_report(result: dict[str, Any]) -> str:
    """The benchmark result as a Markdown page."""
    r, m = result["recipe"], result["machine_before"]
    n = r["size_px"]
    lines = [
        f"# EXR frame cost: {n} x {n}",
        "",
        "Regenerate with `python scripts/bench_exr.py` (logic in `benchmarks/exr_io.py`).",
        "",
        f"Frames (seed {result['seed']}): background {r['background_e']:g} e-/px, two Gaussian spots of "
        f"{r['spot_signal_e']:g} e- (sigma {r['spot_sigma_px']:g} px), shot noise and {r['read_noise_e']:g} e- "
        f"read noise. Noisy photo-electrons: that charge in e-. ADC counts: full well "
        f"{r['full_well_e']:g} e-, gain {r['gain_e_per_adu']:g} e-/ADU, offset {r['offset_adu']:g} ADU, "
        f"{r['adc_bits']}-bit ADC.",
        "",
        f"Median of {result['repeats']}. \"write\" is `write_frame` (encoding, fsync, atomic rename), \"read\" is "
        "`read_frame`; every read was checked bit for bit against the written pixels. Ratio = raw float32 "
        "pixel bytes / file size.",
        "",
        f"Machine: {m['cpu']}, {m['logical_cores']} logical cores ({m['usable_cores']} usable), file system "
        f"{m['file_system']}, OpenEXR {m['openexr']} (global thread count {m['openexr_global_threads']}); "
        f"load average {m['load_average_1_5_15']} (1, 5, 15 min) before, "
        f"{result['machine_after']['load_average_1_5_15']} after. Timings on a loaded machine are upper "
        "bounds of the idle ones.",
        "",
        "| pixels | compression | write (ms) | read (ms) | size (MiB) | ratio |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    previous = None
    for row in result["rows"]:
        label = _LABELS.get(row["frame"], row["frame"]) if row["frame"] != previous else ""
        previous = row["frame"]
        lines.append(f"| {label} | {row['compression']} | {_ms(row['write_median_ms'])} | "
                     f"{_ms(row['read_median_ms'])} | {row['size_bytes'] / 2**20:.2f} | "
                     f"{row['compression_ratio']:.2f} |")
    return "\n".join(lines) + "\n"


def write_report(result: dict[str, Any], out_dir: str | os.PathLike, stem: str = "exr-io") -> tuple[Path, Path]:
    """Write ``STEM.json`` and ``STEM.md`` into ``out_dir`` atomically; return their paths."""
    js, md = _write_report(out_dir, stem, result, markdown_report(result))
    return js, md


def main(argv: list[str] | None = None) -> int:
    """Command line of ``scripts/bench_exr.py``."""
    parser = argparse.ArgumentParser(description="EXR write/read time and size of full frames")
    parser.add_argument("--size", type=int, default=2048, help="frame side in px (default 2048)")
    parser.add_argument("--repeats", type=int, default=5, help="runs per case; medians reported (default 5)")
    parser.add_argument("--compressions", nargs="+", default=["ZIP", "PIZ", "NONE"])
    parser.add_argument("--seed", type=int, default=0, help="seed of the frames (default 0)")
    parser.add_argument("--tmp", default=None, help="folder for the timed files (default: system temp)")
    parser.add_argument("--out", default="docs/benchmarks", help="output folder (default docs/benchmarks)")
    args = parser.parse_args(argv)
    result = run_benchmark(FrameRecipe(size_px=args.size), args.compressions, args.repeats, args.seed, args.tmp)
    js, md = write_report(result, args.out)
    print(markdown_report(result))
    print(f"wrote {js} and {md}")
    return 0
