"""Render-speed benchmark: time per frame by step, campaign throughput, the machine it ran on.

Steps of :meth:`simulator.render.FrameRenderer.render`, timed one by one on the same frames:
``pointing`` (streams and tilts), ``trace`` (Mitsuba + float64 optics), ``spot_windows`` (one batched
Dr.Jit spot-model call), ``placement`` (expected frame), ``detector`` (declared stages on the whole
frame) and ``exr_write`` (:func:`simulator.io.write_frame`: encode, fsync, rename). The first frame,
which builds the Mitsuba scene and compiles the Dr.Jit kernels, is timed apart as ``first_frame_s``.
Campaign throughput is the wall time of :func:`simulator.campaign.run_campaign` into a fresh folder,
start-up of the worker processes included.

``--full-sequences`` also renders both bench sequences end to end (``scenes/wedge-49px.toml``, 1738
frames, and ``scenes/wedge-115px.toml``, 1797 frames) with 2 workers and reports their measured wall
time, frames per second, the workers' CPU time and the load average before, during (sampled) and after:
the whole-sequence figure measured rather than extrapolated. Run it on a quiet machine.
"""
from __future__ import annotations

import argparse
import os
import resource
import shutil
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.harness import Timer, load_average, machine_record
from benchmarks.harness import write_report as _write_report
from simulator.campaign import run_campaign
from simulator.io import write_frame
from simulator.render.frame import FrameRenderer
from simulator.render.truth import frame_truth
from simulator.scene import load_scene

__all__ = ["STEPS", "SEQUENCE_SCENES", "machine_info", "time_frame_steps", "time_campaign", "time_sequence",
           "run_benchmark", "markdown_report", "write_report", "main"]

STEPS = ("pointing", "trace", "spot_windows", "placement", "detector", "exr_write")
#: The bench sequences ``--full-sequences`` renders end to end (1738 and 1797 frames).
SEQUENCE_SCENES = ("scenes/wedge-49px.toml", "scenes/wedge-115px.toml")


def machine_info() -> dict[str, Any]:
    """:func:`benchmarks.harness.machine_record` with OpenEXR."""
    return machine_record(libraries=("openexr",))


def _stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values) * 1e3
    return {"median_ms": float(np.median(a)), "mean_ms": float(a.mean()), "min_ms": float(a.min())}


def time_frame_steps(renderer: FrameRenderer, n_frames: int, out_dir: str | os.PathLike) -> dict[str, Any]:
    """Time each step of frames ``1 .. n_frames`` (frame 0 warms up and is reported as ``first_frame_s``)."""
    if n_frames < 1:
        raise ValueError(f"n_frames={n_frames} must be >= 1")
    with Timer() as first:
        renderer.render(0)
    times: dict[str, list[float]] = {step: [] for step in STEPS}
    total = []
    for index in range(1, n_frames + 1):
        clocks = {step: Timer() for step in STEPS}
        with clocks["pointing"]:
            streams = renderer.streams(index)
            tilts = renderer.tilts(index, streams)
        with clocks["trace"]:
            traced = renderer.trace(tilts)
        with clocks["spot_windows"]:
            windows = renderer.spot_windows(traced)
        with clocks["placement"]:
            expected, lit = renderer.expected_frame(windows)
        with clocks["detector"]:
            image = renderer.detect(expected, lit, streams["detector"])
        with clocks["exr_write"]:
            truth = frame_truth(renderer.scene, index, tilts, traced, windows, renderer.noise.unit)
            write_frame(Path(out_dir) / f"bench_{index:06d}.exr", image, truth, compression=renderer.compression)
        for step, clock in clocks.items():
            times[step].append(clock.wall_s)
        total.append(sum(clock.wall_s for clock in clocks.values()))
    return {"frames": n_frames, "first_frame_s": first.wall_s, "compression": renderer.compression,
            "steps": {step: _stats(v) for step, v in times.items()}, "total": _stats(total)}


def time_campaign(scene_path: str | os.PathLike, overrides: list[str], n_frames: int, workers: int,
                  out_dir: str | os.PathLike) -> dict[str, Any]:
    """Wall time of an ``n_frames`` campaign with ``workers`` processes into the fresh folder ``out_dir``."""
    scene = load_scene(scene_path, overrides)
    renderer = FrameRenderer(scene)
    start = time.time()  # epoch seconds, compared with the frames' modification times
    with Timer() as clock:
        run_campaign(renderer, n_frames, out_dir, workers=workers, scene_hash=scene.scene_hash, seed=renderer.seed,
                     progress=False, compression=renderer.compression)
    wall = clock.wall_s
    done = sorted(p.stat().st_mtime for p in Path(out_dir).glob("frame_*.exr"))
    result = {"workers": workers, "frames": n_frames, "wall_s": wall, "frames_per_s": n_frames / wall}
    if len(done) > workers and done[-1] > done[workers - 1]:
        # After the first `workers` frames every worker is warm: the rest give the steady-state rate.
        result["startup_s"] = done[workers - 1] - start
        result["steady_frames_per_s"] = (len(done) - workers) / (done[-1] - done[workers - 1])
    return result


def time_sequence(scene_path: str | os.PathLike, workers: int = 2, out_dir: str | os.PathLike | None = None,
                  frames: int | None = None, overrides: list[str] | None = None,
                  load_every_s: float = 10.0) -> dict[str, Any]:
    """Render a scene's whole sequence (or its first ``frames``) end to end and time it.

    The frames go to the fresh folder ``out_dir`` (kept), or to a temporary folder deleted afterwards.
    Reports wall time, frames per second, the CPU time of the worker processes (``RUSAGE_CHILDREN``
    over the run; 0 for ``workers=1``, which renders in this process) and the 1-minute load average
    before, after and sampled every ``load_every_s`` seconds during the run.
    """
    overrides = list(overrides or [])
    scene = load_scene(scene_path, overrides)
    n = scene.sequence.frames if frames is None else frames
    samples: list[float] = []
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(load_every_s):
            samples.append(load_average()[0])

    tmp = None if out_dir is not None else tempfile.mkdtemp(prefix="bench_sequence_")
    folder = Path(out_dir) if out_dir is not None else Path(tmp) / "frames"
    if folder.exists() and any(folder.iterdir()):
        raise ValueError(f"out_dir={str(folder)!r} is not empty; the sequence is timed into a fresh folder")
    sampler = threading.Thread(target=sample, daemon=True)
    before, cpu0 = machine_info(), resource.getrusage(resource.RUSAGE_CHILDREN)
    sampler.start()
    try:
        run = time_campaign(scene_path, overrides, n, workers, folder)
    finally:
        stop.set()
        sampler.join()
        cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return {"scene": str(scene_path), "overrides": overrides, "frames": n,
            "sequence_frames": scene.sequence.frames, "full_sequence": n == scene.sequence.frames,
            "workers": workers, "wall_s": run["wall_s"], "frames_per_s": run["frames_per_s"],
            "startup_s": run.get("startup_s"), "steady_frames_per_s": run.get("steady_frames_per_s"),
            "worker_cpu_s": (cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime),
            "load_before_1_5_15": before["load_average_1_5_15"],
            "load_during_1min": {"mean": round(float(np.mean(samples)), 2) if samples else None,
                                 "max": round(max(samples), 2) if samples else None, "samples": len(samples)},
            "load_after_1_5_15": machine_info()["load_average_1_5_15"]}


def run_benchmark(scene_path: str | os.PathLike, frames: int = 10, campaign_frames: int = 12,
                  workers: tuple[int, ...] = (1, 2), overrides: list[str] | None = None,
                  sequence_frames: int | None = None, full_sequences: tuple[str, ...] = (),
                  full_workers: int = 2, full_frames: int | None = None,
                  full_out: str | os.PathLike | None = None) -> dict[str, Any]:
    """Step timings, campaign throughput per worker count and the extrapolated whole-sequence time;
    with ``full_sequences`` (scene files) also those sequences rendered end to end (:func:`time_sequence`,
    ``full_frames`` frames each if given, into ``full_out/<scene stem>`` if given)."""
    overrides = list(overrides or [])
    scene = load_scene(scene_path, overrides)
    sequence = sequence_frames or scene.sequence.frames
    result: dict[str, Any] = {"scene": str(scene_path), "overrides": overrides,
                              "machine_before": machine_info()}
    with tempfile.TemporaryDirectory(prefix="bench_render_") as tmp:
        result["frame"] = time_frame_steps(FrameRenderer(scene), frames, tmp)
        campaigns = []
        for k in workers:
            run = time_campaign(scene_path, overrides, campaign_frames, k, Path(tmp) / f"campaign_w{k}")
            run["sequence_frames"] = sequence
            rate = run.get("steady_frames_per_s", run["frames_per_s"])
            run["sequence_s_extrapolated"] = run.get("startup_s", 0.0) + (sequence - k) / rate
            campaigns.append(run)
        result["campaigns"] = campaigns
    sequences = []
    for path in full_sequences:
        out = None if full_out is None else Path(full_out) / Path(path).stem
        sequences.append(time_sequence(path, full_workers, out, full_frames))
    if sequences:
        result["sequences"] = sequences
    result["machine_after"] = machine_info()
    return result


def markdown_report(result: dict[str, Any]) -> str:
    """The benchmark result as a Markdown page."""
    m, frame = result["machine_before"], result["frame"]
    lines = [
        "# Render speed",
        "",
        f"Scene `{result['scene']}`" + (f" with `{' '.join(result['overrides'])}`" if result["overrides"] else "")
        + f"; EXR compression {frame['compression']}. Regenerate with `python scripts/bench_render.py`.",
        "",
        f"Machine: {m['cpu']}, {m['logical_cores']} logical cores ({m['usable_cores']} usable), shared: "
        f"load average {m['load_average_1_5_15']} (1, 5, 15 min) before, "
        f"{result['machine_after']['load_average_1_5_15']} after. Timings on a loaded machine are upper "
        "bounds of the idle ones.",
        "",
        f"## Time per frame ({frame['frames']} frames after a warm-up frame of {frame['first_frame_s']:.2f} s)",
        "",
        "| step | median (ms) | mean (ms) | min (ms) |",
        "| --- | --- | --- | --- |",
    ]
    for step, s in list(frame["steps"].items()) + [("**total**", frame["total"])]:
        lines.append(f"| {step} | {s['median_ms']:.1f} | {s['mean_ms']:.1f} | {s['min_ms']:.1f} |")
    lines += ["", "## Campaigns", "",
              "| workers | frames | wall (s) | frames/s (wall) | start-up (s) | frames/s (steady) | "
              "whole sequence (extrapolated) |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for c in result["campaigns"]:
        steady = c.get("steady_frames_per_s")
        lines.append(f"| {c['workers']} | {c['frames']} | {c['wall_s']:.1f} | {c['frames_per_s']:.2f} | "
                     f"{c.get('startup_s', float('nan')):.1f} | "
                     f"{steady if steady is None else round(steady, 2)} | "
                     f"{c['sequence_frames']} frames: {c['sequence_s_extrapolated'] / 60:.1f} min |")
    lines += ["", "Start-up is the time until every worker has written its first frame (process start, "
              "imports, the Mitsuba scene, the Dr.Jit kernels); the steady rate comes from the files' "
              "modification times after that. The whole-sequence times are **extrapolated** as "
              "`start-up + (frames - workers) / steady rate` from these short campaigns, not measured "
              "full runs.", ""]
    if result.get("sequences"):
        lines += ["## Whole sequences, measured end to end", "",
                  "| scene | frames | workers | wall (min) | frames/s | worker CPU (s/frame) | "
                  "load before | load during (mean, max) | load after |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for q in result["sequences"]:
            during = q["load_during_1min"]
            frames = str(q["frames"]) + ("" if q["full_sequence"] else f" of {q['sequence_frames']} (partial)")
            lines.append(f"| `{q['scene']}` | {frames} | {q['workers']} | {q['wall_s'] / 60:.2f} | "
                         f"{q['frames_per_s']:.2f} | {q['worker_cpu_s'] / q['frames']:.2f} | "
                         f"{q['load_before_1_5_15']} | {during['mean']}, {during['max']} | "
                         f"{q['load_after_1_5_15']} |")
        lines += ["", "Each sequence is one `run_campaign` into a fresh folder, start-up of the workers "
                  "included (`python scripts/bench_render.py --full-sequences`); load is the 1-minute load "
                  "average, sampled every 10 s during the run.", ""]
    return "\n".join(lines)


def write_report(result: dict[str, Any], out_dir: str | os.PathLike, stem: str = "render-speed") -> tuple[Path, Path]:
    """Write ``STEM.json`` and ``STEM.md`` into ``out_dir`` atomically; return their paths."""
    js, md = _write_report(out_dir, stem, result, markdown_report(result))
    return js, md


def main(argv: list[str] | None = None) -> int:
    """``python scripts/bench_render.py [--frames N] [--campaign-frames M] [--scene S] [--out DIR]
    [--full-sequences [--full-workers K] [--full-frames N] [--full-out DIR]]``."""
    parser = argparse.ArgumentParser(description="Render-speed benchmark (writes render-speed.json and .md)")
    parser.add_argument("--scene", default="scenes/wedge-49px.toml")
    parser.add_argument("--frames", type=int, default=10, help="frames timed step by step (after a warm-up)")
    parser.add_argument("--campaign-frames", type=int, default=12, help="frames of each timed campaign")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker counts to time")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--out", default="docs/benchmarks", help="folder for render-speed.json and .md")
    parser.add_argument("--full-sequences", action="store_true",
                        help="also render both bench sequences (1738 and 1797 frames) end to end and report "
                             "wall time, frames/s and load (quiet machine; about 8 min with 2 workers on 2 cores)")
    parser.add_argument("--full-workers", type=int, default=2, help="workers of the full sequences (default 2)")
    parser.add_argument("--full-frames", type=int, default=None, metavar="N",
                        help="render only the first N frames of each sequence (a quick try; marked partial)")
    parser.add_argument("--full-out", default=None, metavar="DIR",
                        help="keep the sequences' frames in DIR/<scene> (default: a temporary folder, deleted)")
    args = parser.parse_args(argv)
    for name in ("frames", "campaign_frames", "full_workers") + (("full_frames",) if args.full_frames is not None else ()):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')}={getattr(args, name)} must be >= 1")
    result = run_benchmark(args.scene, args.frames, args.campaign_frames, tuple(args.workers), args.overrides,
                           full_sequences=SEQUENCE_SCENES if args.full_sequences else (),
                           full_workers=args.full_workers, full_frames=args.full_frames, full_out=args.full_out)
    write_report(result, args.out)
    print(markdown_report(result))
    return 0
