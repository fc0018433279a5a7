"""Spread a campaign over a Dask cluster: an executor for :func:`run_campaign`'s ``executor=``.

Each Dask task renders one frame and writes its file itself (:func:`render_and_write`), so the workers
must see the campaign folder (a shared file system on a real cluster); the calling process keeps the
manifest.  ``dask[distributed]`` is imported only when this is used.

Example
-------
>>> with dask_executor(n_workers=2) as executor:                        # doctest: +SKIP
...     run_campaign(render_frame, 1738, "out/wedge-49px", scene_hash=h, seed=7, executor=executor)

On a running cluster pass its scheduler address: ``dask_executor("tcp://scheduler:8786")``.
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
from collections.abc import Iterator

__all__ = ["dask_executor"]


@contextlib.contextmanager
def dask_executor(address: str | None = None, n_workers: int = 2,
                  threads_per_worker: int = 1) -> Iterator[cf.Executor]:
    """Yield a ``concurrent.futures.Executor`` that runs tasks on a Dask cluster.

    Parameters
    ----------
    address
        Scheduler address of an existing cluster; ``None`` starts a ``LocalCluster`` of worker
        processes (started with ``spawn``, so Dr.Jit's threads are never forked) for the duration,
        listening on 127.0.0.1 only.
    n_workers, threads_per_worker
        Size of the local cluster (ignored with ``address``); one thread per worker keeps renderers
        that are not thread-safe correct.

    Raises
    ------
    ValueError
        If ``n_workers`` or ``threads_per_worker`` is not an int >= 1.
    ImportError
        If ``dask[distributed]`` is not installed.
    """
    for name, value in (("n_workers", n_workers), ("threads_per_worker", threads_per_worker)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name}={value!r} must be an int >= 1")
    from distributed import Client, LocalCluster

    with contextlib.ExitStack() as stack:
        if address is None:
            cluster = stack.enter_context(LocalCluster(
                n_workers=n_workers, threads_per_worker=threads_per_worker, processes=True,
                host="127.0.0.1", dashboard_address=None))
            client = stack.enter_context(Client(cluster))
        else:
            client = stack.enter_context(Client(address))
        yield client.get_executor(pure=False)
