"""One driver per campaign folder, and no frame written for a driver that is gone.

The driver holds an exclusive ``flock`` on ``DIR/.campaign.lock`` for the whole run and writes a token
into it, ``"HOST PID RANDOM"``.  Every frame it hands out carries that token; the process that rendered
the frame calls :func:`check_lease` after the frame's bytes are on disk and just before renaming them
into place (``before_replace`` of :func:`simulator.io.atomic_write_bytes`), and drops the frame if:

- the token in the lock file is not its own (the run ended, or a newer driver took the folder), or
- on the driver's own host, the lock is no longer held (the driver died: a shared ``flock`` succeeds), or
- on another host (a Dask worker on a shared file system), the lock file's modification time, which the
  driver refreshes every :data:`HEARTBEAT_S` seconds, is more than :data:`STALE_S` seconds older than
  the frame's own temporary file (both stamped by the same file system, so the hosts' clocks do not
  matter).

A dropped frame raises :class:`LeaseLostError` and leaves only its temporary file, which the next run
deletes.
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import socket
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path

from simulator.errors import RefusedError

__all__ = ["LOCK_NAME", "HEARTBEAT_S", "STALE_S", "CampaignLockedError", "LeaseLostError", "hold_folder",
           "check_lease"]

LOCK_NAME = ".campaign.lock"
#: How often the driver refreshes the lock file's modification time (s).
HEARTBEAT_S = 5.0
#: A lock file not refreshed for this long (s, measured on the file system's clock) is a dead driver's.
STALE_S = 60.0


class CampaignLockedError(RefusedError, OSError, RuntimeError):
    """Another run holds the campaign folder (one driver per folder); an ``OSError`` and, as before, a
    ``RuntimeError``."""


class LeaseLostError(OSError):
    """A frame was finished for a driver that no longer holds the folder; it was not written."""


def _read_token(path: Path) -> str:
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            return fh.read(512).strip()
    except FileNotFoundError:
        return ""


@contextlib.contextmanager
def hold_folder(folder: str | os.PathLike) -> Iterator[str]:
    """Hold ``folder``'s lock for the duration; yield this run's token.

    Raises
    ------
    CampaignLockedError
        If another run holds the folder (its token, naming host and PID, is in the message).
    """
    path = Path(folder) / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_token(path).split()
            who = f" (host {holder[0]}, PID {holder[1]})" if len(holder) == 3 else ""
            raise CampaignLockedError(f"another run is rendering into {os.fspath(folder)!r}{who}; one driver "
                                      "per folder: wait for it to finish or stop it, then rerun") from None
        token = f"{socket.gethostname()} {os.getpid()} {uuid.uuid4().hex}"
        os.ftruncate(fd, 0)
        os.pwrite(fd, (token + "\n").encode(), 0)
        os.fsync(fd)
        stop = threading.Event()

        def heartbeat() -> None:
            while not stop.wait(HEARTBEAT_S):
                with contextlib.suppress(OSError):
                    os.utime(fd)

        beat = threading.Thread(target=heartbeat, name="campaign-lease", daemon=True)
        beat.start()
        try:
            yield token
        finally:
            stop.set()
            beat.join()
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def check_lease(folder: str | os.PathLike, token: str, written: str | os.PathLike | None = None) -> None:
    """Raise :class:`LeaseLostError` unless the driver of ``token`` still holds ``folder`` (module notes).

    ``written`` is a file this process just wrote into ``folder`` (the frame's temporary file); its
    modification time is the file system's "now" for the staleness check on another host.
    """
    path = Path(folder) / LOCK_NAME
    current = _read_token(path)
    if current != token:
        raise LeaseLostError(f"the run that asked for this frame no longer holds {os.fspath(folder)!r}; "
                             "the frame was not written")
    host = token.split(" ", 1)[0]
    if host == socket.gethostname():
        fd = os.open(path, os.O_RDONLY)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except BlockingIOError:
                return  # the driver holds its exclusive lock: it is alive
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)
        raise LeaseLostError(f"the driver of {os.fspath(folder)!r} died (its lock is free); the frame was "
                             "not written")
    if written is not None:
        fd = os.open(path, os.O_RDONLY)  # open revalidates cached attributes on NFS (close-to-open)
        try:
            beat = os.fstat(fd).st_mtime
        finally:
            os.close(fd)
        age = os.stat(written).st_mtime - beat
        if age > STALE_S:
            raise LeaseLostError(f"the driver of {os.fspath(folder)!r} has not refreshed its lock for "
                                 f"{age:.0f} s (limit {STALE_S:.0f} s); the frame was not written")
