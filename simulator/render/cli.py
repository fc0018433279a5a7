"""``doublespot render SCENE --frames N --out DIR [--workers K | --dask-workers K | --scheduler ADDR] ...``.

Renders frames ``start .. start + N - 1`` of a scene as a resumable campaign (``docs/rendering.md``):
``DIR/frame_XXXXXX.exr`` and ``DIR/manifest.json``, with a progress bar on stderr. The frames are
rendered in this process, in a local process pool (``--workers``), on a local Dask cluster
(``--dask-workers``, loopback only) or on an existing Dask cluster (``--scheduler``, whose workers must
share ``DIR``); this process keeps the manifest and the progress bar in every case.

Expected failures (a bad option or scene field, a folder that another run holds or that holds another
campaign or a foreign file, a frame too large for the memory, an unreachable scheduler) print one line
``doublespot render: error: ...`` and exit with status 2. SIGTERM and Ctrl-C stop the run after the
frames in flight, which are recorded (exit 143 and 130); the same command resumes.
"""
from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading

_COMPRESSIONS = ("auto", "ZIP", "PIZ", "ZIPS", "RLE", "NONE")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scene", help="scene file (scenes/*.toml)")
    parser.add_argument("--frames", type=int, default=None, metavar="N",
                        help="number of frames (default: the scene's sequence.frames)")
    parser.add_argument("--out", required=True, metavar="DIR", help="campaign folder (created if needed)")
    parser.add_argument("--start", type=int, default=0, metavar="I", help="first frame index (default 0)")
    parser.add_argument("--workers", type=int, default=1, metavar="K",
                        help="processes of a local pool (default 1: render in this process)")
    cluster = parser.add_mutually_exclusive_group()
    cluster.add_argument("--dask-workers", type=int, default=None, metavar="K",
                         help="render on a local Dask cluster of K worker processes (127.0.0.1 only)")
    cluster.add_argument("--scheduler", default=None, metavar="ADDRESS",
                         help="render on the Dask cluster of this scheduler, e.g. tcp://host:8786; its "
                              "workers must see --out at the same path (shared file system)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scene field by its dotted name, validated like the file (repeatable)")
    parser.add_argument("--compression", default="auto", choices=_COMPRESSIONS,
                        help="lossless EXR compression; auto: PIZ with an ADC stage, else ZIP")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _count(name: str, value: int, low: int) -> None:
    if value < low:
        raise ValueError(f"{name}={value} must be an integer >= {low}")


class _Terminated(BaseException):
    """Raised in the main thread by SIGTERM, so the run records its frames in flight and stops."""


def _on_sigterm(signum, frame) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM ends the process at once
    raise _Terminated()


@contextlib.contextmanager
def _sigterm_stops_the_run():
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def _executor(args: argparse.Namespace):
    """``None`` (local pool or this process), or the executor of the Dask cluster the options name."""
    if args.scheduler is None and args.dask_workers is None:
        yield None
        return
    try:
        import distributed  # noqa: F401
    except ImportError as error:
        raise ValueError(f"--scheduler and --dask-workers need Dask ({error}); install it with "
                         "pip install 'dask[distributed]'") from None
    from ..campaign.cluster import dask_executor

    if args.scheduler is not None:
        context = dask_executor(args.scheduler)
    else:
        context = dask_executor(n_workers=args.dask_workers)
    with context as executor:
        yield executor


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).split()) or type(error).__name__


def run(args: argparse.Namespace) -> int:
    from ..campaign import run_campaign
    from .frame import FrameRenderer
    from .memory import check_frame_memory

    try:
        with _sigterm_stops_the_run():
            from ..scene import load_scene

            scene = load_scene(args.scene, args.overrides)
            frames = scene.sequence.frames if args.frames is None else args.frames
            _count("--frames", frames, 1)
            _count("--start", args.start, 0)
            _count("--workers", args.workers, 1)
            if args.dask_workers is not None:
                _count("--dask-workers", args.dask_workers, 1)
            if args.workers != 1 and (args.dask_workers is not None or args.scheduler is not None):
                raise ValueError(f"--workers={args.workers} and a Dask cluster (--dask-workers/--scheduler) were "
                                 "both given; the cluster sets the parallelism, leave --workers out")
            if args.scheduler is None:  # the cluster's workers check their own memory on their first frame
                check_frame_memory(scene.detector.height_px, scene.detector.width_px,
                                   processes=args.dask_workers or args.workers)
            renderer = FrameRenderer(scene)
            compression = renderer.compression if args.compression == "auto" else args.compression
            with _executor(args) as executor:
                summary = run_campaign(renderer, frames, args.out, start=args.start,
                                       workers=args.workers if executor is None else 1, executor=executor,
                                       scene_hash=scene.scene_hash, seed=renderer.seed,
                                       progress=not args.quiet, compression=compression)
    except (ValueError, OSError) as error:  # SceneError, CampaignMismatchError, ... are ValueErrors
        if hasattr(args, "debug"):  # simulator.cli.main reports it: the same line, --debug adds the traceback
            raise
        print(f"doublespot render: error: {_one_line(error)}", file=sys.stderr)
        return 2
    except _Terminated:
        print(f"doublespot render: stopped by SIGTERM; the finished frames are recorded in {args.out}, the same "
              "command resumes", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print(f"doublespot render: interrupted; the finished frames are recorded in {args.out}, the same "
              "command resumes", file=sys.stderr)
        return 130
    print(f"{scene.scene.name}: {len(summary.rendered)} frames rendered ({len(summary.redone)} redone), "
          f"{len(summary.skipped) + len(summary.adopted)} already complete, in {summary.out_dir}")
    return 0
