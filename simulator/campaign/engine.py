"""Run a campaign: render frames ``start .. start + n_frames - 1`` into a folder, resumably.

Each frame is rendered by ``render_frame(i) -> (image, truth)`` and written by the process that rendered
it (so EXR encoding runs in parallel too) to ``DIR/frame_XXXXXX.exr`` atomically; the driver process alone
writes ``DIR/manifest.json`` (:mod:`simulator.campaign.manifest`) after every finished frame.  A rerun
skips the frames whose file matches its recorded SHA-256 and redoes every other one (missing, corrupt,
truncated, or left as a temporary file by a crash).  An unrecorded frame file is adopted only when the
checksum sealed into its own header matches its content; a file the campaign did not write is never
overwritten (:class:`~simulator.campaign.manifest.ForeignFileError`).

The driver holds the folder (:mod:`simulator.campaign.lease`) and its pool workers die with it: each
worker asks the kernel for SIGKILL when its parent dies (``prctl(PR_SET_PDEATHSIG)`` on Linux), watches
its parent from a thread as well, and checks that its driver still holds the folder before renaming a
frame into place.

``render_frame`` must draw all its randomness from ``frame_rng(seed, i)``: then frame ``i`` is the same
file whatever order, process or machine renders it, and serial, process-pool and Dask runs give
byte-identical folders.
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import ctypes
import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from simulator.campaign.lease import LOCK_NAME, check_lease, hold_folder
from simulator.campaign.manifest import (
    MAX_FRAMES,
    CampaignIdentity,
    CampaignMismatchError,
    ForeignFileError,
    FrameRecord,
    Manifest,
    file_sha256,
    frame_name,
)
from simulator.io import (
    FrameFormatError,
    compression_name,
    frame_checksum,
    read_frame,
    read_truth,
    remove_partials,
    software_version,
    write_frame,
)

__all__ = ["CampaignSummary", "render_and_write", "run_campaign", "verify_campaign"]

RenderFrame = Callable[[int], tuple[Any, Mapping[str, Any]]]
_LOCK_NAME = LOCK_NAME
_PR_SET_PDEATHSIG = 1
_WATCH_S = 0.5
_worker_render: RenderFrame | None = None
# Executor (Dask) workers: the run's render_frame, kept between its tasks so its lazy state (spot model,
# kernels) is built once per worker process rather than once per frame.
_cached_render: tuple[str, RenderFrame] | None = None


@dataclass(frozen=True)
class CampaignSummary:
    """What one :func:`run_campaign` call did (frame indices, ascending).

    ``rendered`` lists every frame rendered in this call; ``redone`` the subset whose file was there
    but missing from the manifest, corrupt, truncated or left partial by a crash; ``skipped`` the frames
    already complete; ``adopted`` the frames of this campaign found on disk without a manifest entry
    whose sealed checksum matches their content (recorded, not re-rendered).  ``partials_removed``
    names the final files whose leftover temporary files were deleted.
    """

    out_dir: Path
    rendered: tuple[int, ...]
    skipped: tuple[int, ...]
    redone: tuple[int, ...]
    adopted: tuple[int, ...]
    partials_removed: tuple[str, ...]


def _stamp(truth: Any, identity: CampaignIdentity, index: int) -> dict[str, Any]:
    if not isinstance(truth, Mapping):
        raise ValueError(f"render_frame({index}) returned truth of type {type(truth).__name__}; "
                         "expected a mapping")
    out = dict(truth)
    for key, value in (("scene_hash", identity.scene_hash), ("seed", identity.seed),
                       ("frame_index", index), ("software_version", identity.software_version)):
        if key in out and out[key] != value:
            raise ValueError(f"render_frame({index}) returned truth {key}={out[key]!r}, but the "
                             f"campaign has {key}={value!r}")
        out[key] = value
    return out


def render_and_write(render_frame: RenderFrame, index: int, out_dir: str | os.PathLike,
                     identity: CampaignIdentity, lease: str | None = None) -> FrameRecord:
    """Render frame ``index``, stamp the campaign identity into its truth and write it atomically.

    This is the unit of work sent to a process pool or a Dask worker; the worker must see ``out_dir``
    (a shared file system on a cluster).  Truth fields ``scene_hash``, ``seed``, ``frame_index`` and
    ``software_version`` are filled in; if ``render_frame`` already set one, it must agree.  With a
    ``lease`` (the driver's token, :func:`simulator.campaign.lease.hold_folder`) the frame is renamed
    into place only while that driver still holds the folder; otherwise
    :class:`~simulator.campaign.lease.LeaseLostError` is raised and nothing is written.
    """
    image, truth = _render(render_frame, index)
    return _write(index, image, truth, out_dir, identity, lease)


def _render(render_frame: RenderFrame, index: int) -> tuple[Any, Any]:
    result = render_frame(index)
    if not isinstance(result, tuple) or len(result) != 2:
        raise ValueError(f"render_frame({index}) must return (image, truth), got {type(result).__name__}")
    return result


def _write(index: int, image: Any, truth: Any, out_dir: str | os.PathLike, identity: CampaignIdentity,
           lease: str | None = None) -> FrameRecord:
    """Stamp and write one rendered frame atomically (the second half of :func:`render_and_write`)."""
    name = frame_name(index)
    path = Path(out_dir) / name
    guard = None if lease is None else (lambda tmp: check_lease(out_dir, lease, tmp))
    sha = write_frame(path, image, _stamp(truth, identity, index), channel=identity.channel,
                      compression=identity.compression, before_replace=guard)
    return FrameRecord(index=index, file=name, sha256=sha, bytes=path.stat().st_size)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _die_with_driver(driver_pid: int) -> None:
    """Make this worker process exit as soon as its parent or the driver ``driver_pid`` is gone."""
    parent = os.getppid()
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass

    def orphaned() -> bool:
        return os.getppid() != parent or not _alive(driver_pid)

    if orphaned():  # the driver died before the prctl above took effect
        os._exit(1)

    def watch() -> None:
        while not orphaned():
            threading.Event().wait(_WATCH_S)
        os._exit(1)

    threading.Thread(target=watch, name="campaign-driver-watch", daemon=True).start()


def _init_worker(render_frame: RenderFrame, driver_pid: int | None = None) -> None:
    global _worker_render
    # Ctrl-C goes to the whole process group: the driver handles it (records finished frames, then
    # shuts the pool down); the workers only finish their frame.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if driver_pid is not None:
        _die_with_driver(driver_pid)
    _worker_render = render_frame


def _pool_task(index: int, out_dir: str, identity: CampaignIdentity, lease: str | None = None) -> FrameRecord:
    if _worker_render is None:
        raise RuntimeError("process-pool worker started without its render_frame")
    return render_and_write(_worker_render, index, out_dir, identity, lease)


def _executor_task(render_frame: RenderFrame, index: int, out_dir: str, identity: CampaignIdentity,
                   lease: str) -> FrameRecord:
    """One frame on an executor's worker, reusing the run's first ``render_frame`` copy in this process."""
    global _cached_render
    if _cached_render is None or _cached_render[0] != lease:
        _cached_render = (lease, render_frame)
    return render_and_write(_cached_render[1], index, out_dir, identity, lease)


def _unrecorded_is_adoptable(path: Path, identity: CampaignIdentity, index: int) -> bool:
    """Whether a frame file without a manifest entry is provably complete and this campaign's.

    ``True`` when its sealed checksum matches its content; ``False`` (redo it) when it is this
    campaign's frame but damaged, without a seal (written before seals existed) or another index's.

    Raises
    ------
    ForeignFileError
        If the file is not a frame of this project (not OpenEXR, or no truth header).
    CampaignMismatchError
        If it is a frame of another campaign.
    """
    try:
        truth = read_truth(path)
    except FrameFormatError as exc:
        raise ForeignFileError(
            f"{str(path)!r} is in the way and was not written by a doublespot campaign ({exc}); it is left "
            "untouched and nothing was rendered. Move it away or use another folder.") from exc
    theirs = {key: truth.get(key) for key in ("scene_hash", "seed", "software_version")}
    ours = {"scene_hash": identity.scene_hash, "seed": identity.seed,
            "software_version": identity.software_version}
    if theirs != ours:
        raise CampaignMismatchError(
            f"{str(path)!r} is frame {truth.get('frame_index')!r} of another campaign ({theirs}); this run "
            f"is {ours}, frame {index}. Nothing was changed; use a new folder.")
    if truth.get("frame_index") != index:
        return False  # another frame of this campaign under this name: re-rendering it loses nothing
    try:
        if frame_checksum(path) is None:
            return False
        read_frame(path, channel=identity.channel)  # decodes the pixels and checks the seal
    except FrameFormatError:
        return False
    return True


def _validate(n_frames: Any, start: Any, workers: Any, scene_hash: Any, seed: Any, executor: Any,
              render_frame: Any, channel: Any) -> None:
    def count(name: str, value: Any, low: int) -> None:
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{name}={value!r} must be an int >= {low}")

    count("n_frames", n_frames, 0)
    count("start", start, 0)
    count("workers", workers, 1)
    count("seed", seed, 0)
    if start + n_frames > MAX_FRAMES:
        raise ValueError(f"start + n_frames = {start + n_frames} must be <= {MAX_FRAMES} (six-digit names)")
    for name, value in (("scene_hash", scene_hash), ("channel", channel)):
        if not isinstance(value, str) or not value:
            raise ValueError(f"{name}={value!r} must be a non-empty str")
    if executor is not None and workers != 1:
        raise ValueError(f"workers={workers} and an executor were both given; the executor sets the "
                         "parallelism, leave workers=1")
    if not callable(render_frame):
        raise ValueError(f"render_frame={render_frame!r} must be callable as render_frame(i)")


def _plan(manifest: Manifest, out: Path, identity: CampaignIdentity, indices: range,
          ) -> tuple[list[int], list[int], list[int], list[FrameRecord]]:
    """Sort the requested frames into skipped, to render, redone (subset) and adopted records.

    A recorded frame whose file differs from its checksum is redone (the campaign wrote that name); an
    unrecorded file is adopted, redone or refused by :func:`_unrecorded_is_adoptable`.  Nothing is
    changed here, so a refusal leaves the folder as it was.
    """
    skipped, todo, redone, adopted = [], [], [], []
    for index in indices:
        name = frame_name(index)
        path = out / name
        entry = manifest.frames.get(name)
        if not os.path.lexists(path):
            if entry is not None:
                redone.append(index)
            todo.append(index)
        elif not path.is_file():
            raise ForeignFileError(f"{str(path)!r} is in the way and is not a regular file; it is left "
                                   "untouched and nothing was rendered. Move it away or use another folder.")
        elif entry is not None and file_sha256(path) == entry["sha256"]:
            skipped.append(index)
        elif entry is None and _unrecorded_is_adoptable(path, identity, index):
            adopted.append(FrameRecord(index, name, file_sha256(path), path.stat().st_size))
        else:
            redone.append(index)
            todo.append(index)
    return skipped, todo, redone, adopted


def _run_pipelined(render_frame: RenderFrame, todo: list[int], out: Path, identity: CampaignIdentity,
                   done: Callable[[FrameRecord], None]) -> None:
    """One process: frame ``i`` is written and recorded by one writer thread while frame ``i + 1`` renders
    (OpenEXR's encoder, zlib and hashlib release the GIL, so the two overlap on two cores). The writer
    records each frame (``done``) right after its file is in place and before it starts the next, so the
    folder is what a serial run leaves at every instant, a kill included; at most one rendered frame waits.
    If a render fails, the frame being written is finished and recorded before the error propagates; a
    failed write stops the run with its error. The bytes of every frame are those :func:`render_and_write`
    writes."""

    def write_and_record(index: int, image: Any, truth: Any) -> None:
        done(_write(index, image, truth, out, identity))

    with cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix="frame-writer") as writer:
        pending: cf.Future | None = None
        try:
            for index in todo:
                image, truth = _render(render_frame, index)
                if pending is not None:
                    pending.result()                   # the previous frame is written and recorded
                pending = writer.submit(write_and_record, index, image, truth)
        except BaseException:
            if pending is not None:
                try:
                    pending.result()
                except Exception:  # the render's error is the one to report
                    pass
            raise
        if pending is not None:
            pending.result()


def _run_parallel(submit: Callable[[int], cf.Future], todo: list[int], done: Callable[[FrameRecord], None],
                  ) -> None:
    futures = [submit(index) for index in todo]
    handled = set()
    try:
        for future in cf.as_completed(futures):
            handled.add(future)
            done(future.result())
    except BaseException:
        for future in futures:
            future.cancel()
        cf.wait(futures)
        for future in futures:
            if future not in handled and not future.cancelled() and future.exception() is None:
                done(future.result())
        raise


def run_campaign(render_frame: RenderFrame, n_frames: int, out_dir: str | os.PathLike, start: int = 0,
                 workers: int = 1, *, scene_hash: str, seed: int, progress: bool = True,
                 executor: cf.Executor | None = None, channel: str = "Y", compression: str = "ZIP",
                 mp_context: str = "spawn") -> CampaignSummary:
    """Render frames ``start, ..., start + n_frames - 1`` of a campaign into ``out_dir``, resumably.

    Parameters
    ----------
    render_frame
        ``render_frame(i) -> (image, truth)``: image a 2-D array ``[row, col]`` (stored as float32),
        truth a mapping with the ``spots`` of :mod:`simulator.io.truth`.  Its randomness must derive only
        from ``frame_rng(seed, i)``.  For ``workers > 1`` or an ``executor`` it must be picklable; in a
        process pool it is sent once per worker process.
    n_frames, start
        The frame range; frame indices are below 1_000_000.
    out_dir
        Campaign folder, created if needed.  It receives ``frame_XXXXXX.exr`` and ``manifest.json``.
    workers
        Processes of a local pool (``concurrent.futures.ProcessPoolExecutor`` with the
        ``mp_context`` start method; ``fork`` is not offered, as Dr.Jit's LLVM threads do not survive
        it).  1 renders in this process.
    scene_hash, seed
        Campaign identity together with the software version, ``channel`` and ``compression``; a
        folder holding another identity is refused.
    progress
        Show a tqdm progress bar (on stderr).
    executor
        Any ``concurrent.futures.Executor`` to render on instead of a local pool, e.g. a Dask
        cluster's (:func:`simulator.campaign.cluster.dask_executor`); its workers must see ``out_dir``.
    channel, compression
        EXR channel name and lossless compression (see :func:`simulator.io.write_frame`).
    mp_context
        ``"spawn"`` or ``"forkserver"``.

    Returns
    -------
    CampaignSummary
        Which frames were rendered, skipped, redone and adopted.

    Raises
    ------
    CampaignMismatchError
        If ``out_dir`` holds another campaign's manifest or frames (nothing is changed).
    ForeignFileError
        If a frame's name in ``out_dir`` is taken by a file no doublespot campaign wrote (nothing is
        changed).
    ValueError
        For invalid arguments (named with their value and allowed range).
    CampaignLockedError
        If another run holds the folder (an ``OSError`` and, as before, a ``RuntimeError``).
    Exception
        Whatever ``render_frame`` raised; the frames finished before it are recorded and the manifest's
        status is ``"interrupted"``, so a rerun resumes.
    """
    _validate(n_frames, start, workers, scene_hash, seed, executor, render_frame, channel)
    if mp_context not in ("spawn", "forkserver"):
        raise ValueError(f"mp_context={mp_context!r} must be 'spawn' or 'forkserver'")
    identity = CampaignIdentity(scene_hash=scene_hash, seed=seed, software_version=software_version(),
                                channel=channel, compression=compression_name(compression))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with hold_folder(out) as lease:
        manifest = Manifest.load(out)
        if manifest is None:
            manifest = Manifest(identity)
        else:
            manifest.check_identity(identity, out)
        skipped, todo, redone, adopted = _plan(manifest, out, identity, range(start, start + n_frames))
        partials = remove_partials(out)
        redone_set = set(redone) | {i for i in todo if frame_name(i) in partials}
        for record in adopted:
            manifest.record(record)
        for index in todo:
            manifest.forget(frame_name(index))
        manifest.request(start, start + n_frames)
        manifest.status = "running"
        manifest.save(out)

        bar = tqdm(total=n_frames, initial=n_frames - len(todo), unit="frame", desc=out.name,
                   disable=not progress)
        rendered: list[int] = []

        def done(record: FrameRecord) -> None:
            manifest.record(record)
            manifest.save(out)
            rendered.append(record.index)
            bar.update(1)

        try:
            if executor is None and workers == 1:
                _run_pipelined(render_frame, todo, out, identity, done)
            elif executor is not None:
                _run_parallel(lambda i: executor.submit(_executor_task, render_frame, i, str(out), identity,
                                                        lease), todo, done)
            elif todo:
                pool = cf.ProcessPoolExecutor(max_workers=min(workers, len(todo)),
                                              mp_context=multiprocessing.get_context(mp_context),
                                              initializer=_init_worker, initargs=(render_frame, os.getpid()))
                try:
                    _run_parallel(lambda i: pool.submit(_pool_task, i, str(out), identity, lease), todo, done)
                except BaseException:
                    # A signal raised while the pool was starting (SIGTERM from the CLI) can leave its manager
                    # thread unstarted, and shutdown then fails with a RuntimeError that would hide the
                    # signal; the workers die with the driver all the same (_die_with_driver).
                    with contextlib.suppress(RuntimeError):
                        pool.shutdown(wait=True)
                    raise
                pool.shutdown(wait=True)
        except BaseException:
            manifest.status = "interrupted"
            manifest.save(out)
            raise
        finally:
            bar.close()
        manifest.status = "complete" if manifest.n_done() == len(manifest.requested_indices()) else "running"
        manifest.save(out)
    return CampaignSummary(out_dir=out, rendered=tuple(sorted(rendered)), skipped=tuple(skipped),
                           redone=tuple(sorted(redone_set)),
                           adopted=tuple(r.index for r in adopted), partials_removed=tuple(partials))


def verify_campaign(out_dir: str | os.PathLike) -> dict[str, str]:
    """Check every frame the manifest of ``out_dir`` records; return ``{file: problem}`` (empty if all good).

    A problem is ``"missing"`` or ``"sha256 mismatch"``; requested frames without an entry are
    ``"not rendered"``.
    """
    out = Path(out_dir)
    manifest = Manifest.load(out)
    if manifest is None:
        raise FileNotFoundError(f"no campaign manifest in {str(out)!r}")
    problems = {}
    for name, entry in sorted(manifest.frames.items()):
        path = out / name
        if not path.is_file():
            problems[name] = "missing"
        elif file_sha256(path) != entry["sha256"]:
            problems[name] = "sha256 mismatch"
    for index in manifest.requested_indices():
        if frame_name(index) not in manifest.frames:
            problems[frame_name(index)] = "not rendered"
    return problems
