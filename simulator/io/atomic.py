"""Atomic file writes: a reader never sees a partial file under the final name.

The bytes go to a temporary file in the destination folder (same file system, so the rename is atomic),
are flushed and ``fsync``-ed, and the temporary file is renamed over the final name with
:func:`os.replace`; the folder is then ``fsync``-ed so the rename itself survives a power cut.  A crash
at any point leaves either the old file (or none) or the complete new one under the final name; what it
can leave behind is a temporary file ``.doublespot-NAME.XXXX.partial`` whose name :func:`is_partial_name`
recognises, which :func:`remove_partials` clears.  The ``.doublespot-`` prefix is the project's own, so
a user's ``.notes.old.partial`` is never taken for one.

This module is the only place in the project that renames a file into place
(``tests/io/test_atomic_only_writer.py`` checks that); every file the library and the scripts write goes
through one of its writers (the one exception, a training run's append-only ``train_log.jsonl``, is
appended line by line and fsync-ed: ``estimator.net.train``):

- :func:`atomic_write_bytes`: bytes;
- :func:`atomic_write_text`: text (UTF-8 by default);
- :func:`atomic_write_json`: a JSON document (indented, newline-terminated);
- :func:`write_json_and_markdown`: a report's ``STEM.json`` and ``STEM.md``;
- :func:`save_figure`: a matplotlib figure, rendered in memory in the format the suffix names;
- :func:`atomic_write_npz`: a dict of arrays as ``.npz``;
- :func:`atomic_copy_file`: a copy of another file;
- :func:`atomic_write_with`: a third-party writer that insists on a file name of its own (a mesh's
  ``write_ply``, ``onnx.save``): it writes to the temporary file, which then goes into place as above.
"""
from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["PARTIAL_PREFIX", "PARTIAL_SUFFIX", "atomic_write_bytes", "atomic_write_text", "atomic_write_json",
           "atomic_write_npz", "atomic_write_with", "atomic_copy_file", "save_figure", "file_sha256",
           "write_json_and_markdown", "is_partial_name", "partial_target", "remove_partials"]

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


def _folder_of(path: Path) -> Path:
    return path.parent if str(path.parent) else Path(".")


def _new_partial(path: Path) -> tuple[int, str]:
    return tempfile.mkstemp(prefix=f"{PARTIAL_PREFIX}{path.name}.", suffix=PARTIAL_SUFFIX, dir=_folder_of(path))


def _commit(tmp: str, path: Path, before_replace: Callable[[Path], None] | None) -> None:
    """Make the (already fsync-ed) temporary file ``tmp`` the file ``path``; on any failure delete it."""
    try:
        os.chmod(tmp, _FILE_MODE)
        if before_replace is not None:
            before_replace(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _fsync_dir(_folder_of(path))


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
    fd, tmp = _new_partial(path)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _commit(tmp, path, before_replace)


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (:func:`atomic_write_bytes`), encoded with ``encoding``;
    return the path.  No newline translation: what ``text`` holds is what the file holds."""
    path = Path(path)
    atomic_write_bytes(path, text.encode(encoding))
    return path


def atomic_write_json(path: str | os.PathLike, obj: Any, *, indent: int | None = 2, sort_keys: bool = False,
                      allow_nan: bool = True, default: Callable[[Any], Any] | None = None) -> Path:
    """Write ``obj`` as JSON (``json.dumps`` with these options, plus a final newline) to ``path``
    atomically; return the path.  ``allow_nan=False`` refuses NaN and infinities (``ValueError``) before
    anything is written."""
    import json

    text = json.dumps(obj, indent=indent, sort_keys=sort_keys, allow_nan=allow_nan, default=default) + "\n"
    return atomic_write_text(path, text)


def atomic_write_with(path: str | os.PathLike, write: Callable[[Path], None],
                      before_replace: Callable[[Path], None] | None = None) -> Path:
    """Let ``write`` write the file, then put it in place atomically; return the path.

    For writers that take a file name and nothing else (a mesh's ``write_ply``, ``onnx.save``):
    ``write`` is called with the name of a temporary file in the destination folder (the writer may
    replace it but must write it under that name); once it returns, the file is ``fsync``-ed and renamed
    over ``path`` as in :func:`atomic_write_bytes`.  If ``write`` raises, the temporary file is deleted
    and ``path`` is left as it was.
    """
    path = Path(path)
    fd, tmp = _new_partial(path)
    os.close(fd)
    try:
        write(Path(tmp))
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _commit(tmp, path, before_replace)
    return path


def atomic_copy_file(source: str | os.PathLike, path: str | os.PathLike) -> Path:
    """Copy the content of the file ``source`` to ``path`` atomically; return the path."""
    import shutil

    return atomic_write_with(path, lambda tmp: shutil.copyfile(source, tmp))


def atomic_write_npz(path: str | os.PathLike, arrays: dict[str, Any], compressed: bool = False) -> Path:
    """Write ``arrays`` as a ``.npz`` (``numpy.savez``, or ``numpy.savez_compressed`` with ``compressed``)
    to ``path`` atomically; return the path.  ``path`` is used as given (numpy would add ``.npz``)."""
    import io

    import numpy as np

    buffer = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buffer, **arrays)
    atomic_write_bytes(path, buffer.getvalue())
    return Path(path)


def save_figure(fig, path: str | os.PathLike, **savefig_kwargs: Any) -> Path:
    """Render the matplotlib figure ``fig`` in memory (``fig.savefig`` into a buffer) and write it to
    ``path`` atomically; return the path.

    The format is ``savefig_kwargs["format"]`` if given, else the suffix of ``path`` (``.png``, ``.pdf``,
    ``.svg``, ...), else matplotlib's ``savefig.format`` setting.  Other keywords (``dpi``, ...) go to
    ``fig.savefig``.  The figure is not closed.
    """
    import io

    path = Path(path)
    fmt = savefig_kwargs.pop("format", None) or path.suffix.lstrip(".").lower() or None
    if fmt is None:
        import matplotlib

        fmt = matplotlib.rcParams["savefig.format"]
    buffer = io.BytesIO()
    fig.savefig(buffer, format=fmt, **savefig_kwargs)
    atomic_write_bytes(path, buffer.getvalue())
    return path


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
