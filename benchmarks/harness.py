"""What every benchmark shares: the timer, the record of the machine it ran on, the report writer.

Timer
    :class:`Timer` times one block (wall seconds from ``time.perf_counter``, CPU seconds of this process
    from ``time.process_time``, all its threads), calling an optional ``sync`` before each clock reading
    (``drjit.sync_thread`` for Dr.Jit work, which runs asynchronously). :func:`time_calls` times repeated
    calls of one function with it, after untimed warm-up calls, for a number of calls and/or a time budget.

Machine record
    :func:`machine_record` describes the machine at the moment it is called: CPU model, logical cores and
    the cores this process may use, the 1/5/15-minute load average, the platform, Python and numpy
    versions, the BLAS thread settings, and on request the versions and thread counts of other libraries.
    A benchmark takes one record before and one after (``machine_before`` / ``machine_after``), or one
    record plus :func:`load_average` at the end, so a reader can judge how loaded the machine was.

    The record is the union of the keys the reports in ``docs/benchmarks`` carry, so each report keeps the
    keys it had: ``cpu`` and ``cpu_model`` are the same string, ``logical_cores`` and ``cores`` the same
    count (``os.cpu_count()``).

Writer
    :func:`write_report` writes ``STEM.json``, ``STEM.md`` and the report's figures (PNG, rendered in
    memory) through the project's atomic writer :mod:`simulator.io.atomic`: a reader never sees a partial
    report.
"""
from __future__ import annotations

import io
import json
import os
import platform
import statistics
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from simulator.io.atomic import atomic_write_bytes

__all__ = ["Timer", "Timings", "time_calls", "load_average", "machine_record", "LIBRARIES", "write_report"]


# --------------------------------------------------------------------------------------------------- timer
class Timer:
    """Wall and process-CPU seconds of a ``with`` block (or between :meth:`start` and :meth:`stop`).

    Parameters
    ----------
    sync : callable, optional
        Called (no arguments) just before each clock reading, e.g. ``drjit.sync_thread`` so the block's
        asynchronous work is finished inside the timed interval.

    Attributes
    ----------
    wall_s, cpu_s : float
        Set when the block exits (also when it raises).

    Examples
    --------
    >>> with Timer() as t:
    ...     _ = sum(range(1000))
    >>> t.wall_s >= 0 and t.cpu_s >= 0
    True
    """

    def __init__(self, sync: Callable[[], Any] | None = None) -> None:
        self.sync = sync
        self.wall_s = float("nan")
        self.cpu_s = float("nan")

    def start(self) -> Timer:
        """Start the clocks (what entering the ``with`` block does); return the timer."""
        if self.sync is not None:
            self.sync()
        self._cpu0, self._wall0 = time.process_time(), time.perf_counter()
        return self

    def stop(self) -> Timer:
        """Read the clocks into :attr:`wall_s` and :attr:`cpu_s` (what leaving the block does)."""
        if self.sync is not None:
            self.sync()
        self.wall_s = time.perf_counter() - self._wall0
        self.cpu_s = time.process_time() - self._cpu0
        return self

    def __enter__(self) -> Timer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


@dataclass
class Timings:
    """Seconds of each timed call of :func:`time_calls` and the value the last call returned."""

    wall_s: list[float] = field(default_factory=list)
    cpu_s: list[float] = field(default_factory=list)
    result: Any = None

    @property
    def calls(self) -> int:
        return len(self.wall_s)

    @property
    def median_wall_s(self) -> float:
        return statistics.median(self.wall_s)

    @property
    def min_wall_s(self) -> float:
        return min(self.wall_s)

    @property
    def median_cpu_s(self) -> float:
        return statistics.median(self.cpu_s)


def time_calls(fn: Callable[[], Any], repeats: int = 1, *, warmup: int = 0, budget_s: float = 0.0,
               sync: Callable[[], Any] | None = None) -> Timings:
    """Call ``fn()`` ``warmup`` times untimed, then time it (:class:`Timer`) until it has run at least
    ``repeats`` times and ``budget_s`` wall seconds have passed since the first timed call began.

    Raises
    ------
    ValueError
        If ``repeats < 1``, ``warmup < 0`` or ``budget_s`` is negative or not finite.
    """
    if isinstance(repeats, bool) or int(repeats) != repeats or repeats < 1:
        raise ValueError(f"repeats: {repeats!r} must be an integer >= 1")
    if isinstance(warmup, bool) or int(warmup) != warmup or warmup < 0:
        raise ValueError(f"warmup: {warmup!r} must be an integer >= 0")
    if not (budget_s >= 0 and budget_s != float("inf")):
        raise ValueError(f"budget_s: {budget_s!r} must be finite and >= 0")
    for _ in range(warmup):
        fn()
    out = Timings()
    start = time.perf_counter()
    while out.calls < repeats or time.perf_counter() - start < budget_s:
        with Timer(sync) as t:
            out.result = fn()
        out.wall_s.append(t.wall_s)
        out.cpu_s.append(t.cpu_s)
    return out


# --------------------------------------------------------------------------------------------------- machine
def load_average() -> list[float] | None:
    """The 1, 5 and 15-minute load average rounded to 0.01, or ``None`` where the system has none."""
    if not hasattr(os, "getloadavg"):
        return None
    return [round(v, 2) for v in os.getloadavg()]


def _scipy() -> dict[str, Any]:
    import scipy

    return {"scipy": scipy.__version__}


def _openexr() -> dict[str, Any]:
    import OpenEXR

    return {"openexr": getattr(OpenEXR, "__version__", "unknown")}


def _drjit() -> dict[str, Any]:
    try:
        from simulator.backend import drjit_llvm

        drjit_llvm()
        import drjit
    except Exception as err:  # the record still describes the machine without Dr.Jit
        return {"drjit": None, "drjit_threads": None, "drjit_error": str(err)}
    return {"drjit": drjit.__version__, "drjit_threads": int(drjit.thread_count())}


def _torch() -> dict[str, Any]:
    try:
        import torch
    except ModuleNotFoundError:
        return {"torch": None, "torch_threads": None}
    return {"torch": torch.__version__, "torch_threads": int(torch.get_num_threads())}


#: Libraries :func:`machine_record` can describe, and the keys each adds.
LIBRARIES: dict[str, Callable[[], dict[str, Any]]] = {
    "scipy": _scipy,            # scipy
    "openexr": _openexr,        # openexr
    "drjit": _drjit,            # drjit, drjit_threads (None and drjit_error where Dr.Jit does not load)
    "torch": _torch,            # torch, torch_threads (None where PyTorch is not installed)
}


def machine_record(libraries: Iterable[str] = (), **extra: Any) -> dict[str, Any]:
    """The machine now: a JSON-ready dict.

    Keys: ``cpu`` and ``cpu_model`` (the CPU's model name), ``logical_cores`` and ``cores``
    (``os.cpu_count()``), ``usable_cores`` (cores this process may run on), ``load_average_1_5_15``
    (:func:`load_average`), ``platform``, ``python``, ``numpy``, ``openblas_num_threads`` and
    ``omp_num_threads`` (the environment's settings, ``None`` where unset); then those of each name of
    ``libraries`` (see :data:`LIBRARIES`), then ``extra``.

    Raises
    ------
    ValueError
        If ``libraries`` names a library :data:`LIBRARIES` does not know.
    """
    import numpy as np

    from simulator.machine import cpu_model

    names = list(libraries)
    unknown = [n for n in names if n not in LIBRARIES]
    if unknown:
        raise ValueError(f"libraries: {unknown} unknown; known: {list(LIBRARIES)}")
    cpu, cores = cpu_model(), os.cpu_count()
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else cores
    record: dict[str, Any] = {
        "cpu": cpu, "cpu_model": cpu, "logical_cores": cores, "cores": cores, "usable_cores": usable,
        "load_average_1_5_15": load_average(), "platform": platform.platform(),
        "python": platform.python_version(), "numpy": np.__version__,
        "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
    }
    for name in names:
        record.update(LIBRARIES[name]())
    record.update(extra)
    return record


# --------------------------------------------------------------------------------------------------- writer
def write_report(out_dir: str | os.PathLike, stem: str, result: Any, markdown: str, *,
                 figures: Mapping[str, Any] | None = None, indent: int = 2,
                 default: Callable[[Any], Any] | None = None, dpi: int = 120) -> list[Path]:
    """Write ``STEM.json`` (``json.dumps(result, indent=indent, default=default)`` and a newline),
    ``STEM.md`` (``markdown``) and each figure into ``out_dir`` (created if missing), each atomically.

    Parameters
    ----------
    figures
        File name (``.png``) -> matplotlib figure; each is rendered into memory as PNG at ``dpi`` and
        written with :func:`simulator.io.atomic.atomic_write_bytes`, then closed.

    Returns
    -------
    list of Path
        The JSON, the Markdown, then the figures in the order given.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    js, md = out / f"{stem}.json", out / f"{stem}.md"
    atomic_write_bytes(js, (json.dumps(result, indent=indent, default=default) + "\n").encode())
    atomic_write_bytes(md, markdown.encode())
    paths = [js, md]
    for name, fig in (figures or {}).items():
        import matplotlib.pyplot as plt

        buffer = io.BytesIO()
        try:
            fig.savefig(buffer, format="png", dpi=dpi)
        finally:
            plt.close(fig)
        atomic_write_bytes(out / name, buffer.getvalue())
        paths.append(out / name)
    return paths
