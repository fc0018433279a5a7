"""Wall-clock throughput of an estimator, batched and one spot at a time, and the machine it ran on.

Times are ``time.perf_counter`` wall seconds on this machine, under whatever else runs on it: the
machine record (:func:`machine_info`) carries the load average before and after so a reader can judge.
"""
from __future__ import annotations

import os
import platform
import time
from typing import Any

import numpy as np

from simulator.machine import cpu_model

__all__ = ["timed_estimate", "single_spot_rate", "machine_info", "set_threads"]


def timed_estimate(est: Any, windows: np.ndarray, priors: np.ndarray | None, warmup: int = 8,
                   azimuth_rad: np.ndarray | None = None) -> tuple[Any, float]:
    """Run ``est.estimate(windows, priors, azimuth_rad=...)`` on the whole batch once, after a warm-up on
    its first ``warmup`` spots (kernel compilation, caches); return the :class:`estimator.Estimate` and the
    wall seconds of the batched call."""
    n = windows.shape[0]
    if warmup > 0 and n:
        k = min(warmup, n)
        est.estimate(windows[:k], None if priors is None else priors[:k],
                     azimuth_rad=None if azimuth_rad is None else azimuth_rad[:k])
    t0 = time.perf_counter()
    result = est.estimate(windows, priors, azimuth_rad=azimuth_rad)
    return result, time.perf_counter() - t0


def single_spot_rate(est: Any, windows: np.ndarray, priors: np.ndarray | None, n_spots: int,
                     budget_s: float = 10.0) -> dict[str, Any]:
    """Spots per second calling ``est`` with batches of one, after one warm-up call.

    At most ``n_spots`` spots (the first ones), and it stops early once ``budget_s`` wall seconds are
    spent (at least one timed call). Returns ``{"spots_per_s_single", "n_single"}``.
    """
    n = min(int(n_spots), windows.shape[0])
    if n < 1:
        return {"spots_per_s_single": None, "n_single": 0}
    est.estimate(windows[:1], None if priors is None else priors[:1])
    done, t0 = 0, time.perf_counter()
    for k in range(n):
        est.estimate(windows[k:k + 1], None if priors is None else priors[k:k + 1])
        done += 1
        if time.perf_counter() - t0 > budget_s:
            break
    seconds = time.perf_counter() - t0
    return {"spots_per_s_single": done / seconds, "n_single": done}


def set_threads(threads: int | None) -> None:
    """Set the torch (when torch is importable) and Dr.Jit thread counts; ``None`` leaves the defaults."""
    if threads is None:
        return
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads: {threads!r} must be an integer >= 1")
    from simulator.backend import drjit_llvm

    drjit_llvm()
    import drjit

    drjit.set_thread_count(threads)
    try:
        import torch
    except ModuleNotFoundError:
        return
    torch.set_num_threads(threads)


def machine_info() -> dict[str, Any]:
    """CPU model, logical cores, the torch and Dr.Jit thread counts, the 1/5/15-minute load average,
    Python and library versions."""
    info: dict[str, Any] = {
        "cpu_model": cpu_model(),
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }
    try:
        from simulator.backend import drjit_llvm

        drjit_llvm()
        import drjit

        info["drjit"] = drjit.__version__
        info["drjit_threads"] = int(drjit.thread_count())
    except Exception as err:  # the report still describes the machine without Dr.Jit
        info["drjit_threads"] = None
        info["drjit_error"] = str(err)
    try:
        import torch
    except ModuleNotFoundError:
        info["torch"], info["torch_threads"] = None, None
    else:
        info["torch"], info["torch_threads"] = torch.__version__, int(torch.get_num_threads())
    return info
