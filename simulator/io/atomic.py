"""Atomic file writes: a reader never sees a partial file under the final name.

The bytes go to a temporary file in the destination folder (same file system, so the rename is atomic),
are flushed and ``fsync``-ed, and the temporary file is renamed over the final name with
:func:`os.replace`; the folder is then ``fsync``-ed so the rename itself survives a power cut.  A crash
at any point leaves either the old file (or none) or the complete new one under the final name; what it
can leave behind is a temporary file ``.doublespot-NAME.XXXX.partial`` whose name :func:`is_partial_name`
recognises, which :func:`remove_partials` clears.  The ``.doublespot-`` prefix is the project's own, so
a user's ``.notes.old.partial`` is never taken for one.
"""
from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

__all__ = ["PARTIAL_PREFIX", "PARTIAL_SUFFIX", "atomic_write_bytes", "file_sha256", "write_json_and_markdown",
           "is_partial_name", "partial_target", "remove_partials"]

PARTIAL_PREFIX = ".doublespot-"
PARTIAL_SUFFIX = ".partial"
_FILE_MODE = 0o644


def is_partial_name(name: str) -> bool:
    """Whether ``name`` (a bare file name) is a temporary file left by :func:`atomic_write_bytes`:
    ``.doublespot-NAME.XXXX.partial`` with a non-empty ``NAME`` and ``XXXX``."""
    if not (name.startswith(PARTIAL_PREFIX) and name.endswith(PARTIAL_SUFFIX)):
        return False
    target, dot, random = name[len(PARTIAL_PREFIX):-len(PARTIAL_SUFFIX)].rpartition(".")
    return bool(target and dot and random)


def partial_target(name: str) -> str:
    """The final file name a temporary file ``.doublespot-NAME.XXXX.partial`` was going to become."""
    if not is_partial_name(name):
        raise ValueError(f"name={name!r} is not a temporary file of an atomic write")
    return name[len(PARTIAL_PREFIX):-len(PARTIAL_SUFFIX)].rpartition(".")[0]


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | os.PathLike, data: bytes,
                       before_replace: Callable[[Path], None] | None = None) -> None:
    """Write ``data`` to ``path`` atomically (temporary file + fsync + :func:`os.replace`).

    Parameters
    ----------
    path
        Final file name; its folder must exist.  An existing file is replaced only once the new
        content is complete on disk.
    data
        The complete file content.
    before_replace
        Called with the temporary file's path once its content is on disk, just before the rename; if
        it raises, the temporary file is deleted, ``path`` is left as it was and the exception
        propagates (a campaign worker checks here that its driver still holds the folder).

    Raises
    ------
    FileNotFoundError
        If the folder of ``path`` does not exist.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f"{PARTIAL_PREFIX}{path.name}.", suffix=PARTIAL_SUFFIX, dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _FILE_MODE)
        if before_replace is not None:
            before_replace(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _fsync_dir(folder)


def remove_partials(folder: str | os.PathLike) -> list[str]:
    """Delete the temporary files that interrupted atomic writes left in ``folder``.

    Returns the sorted names of the final files they were meant to become.  Only names matching the
    pattern of :func:`atomic_write_bytes` (``.doublespot-NAME.XXXX.partial``) are touched; temporary
    files of versions before that prefix (``.NAME.XXXX.partial``) are left alone, as are users' files.
    """
    folder = Path(folder)
    targets = []
    for entry in folder.iterdir():
        if entry.is_file() and is_partial_name(entry.name):
            targets.append(partial_target(entry.name))
            with contextlib.suppress(FileNotFoundError):
                entry.unlink()
    return sorted(targets)


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 (hex) of the file at ``path``, read in 1 MiB chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def write_json_and_markdown(out_dir: str | os.PathLike, stem: str, result, markdown: str) -> tuple[Path, Path]:
    """Write a benchmark's ``STEM.json`` (``result``, indented) and ``STEM.md`` into ``out_dir``
    atomically; return their paths."""
    import json

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    js, md = out / f"{stem}.json", out / f"{stem}.md"
    atomic_write_bytes(js, (json.dumps(result, indent=2) + "\n").encode())
    atomic_write_bytes(md, markdown.encode())
    return js, md
