"""Byte-reproducible ``.npz`` shards and their loading.

``numpy.savez`` stamps each zip member with the current time, so two runs with the same seed would differ
in bytes; :func:`write_shard` writes the same format with a fixed timestamp, atomically.
"""
from __future__ import annotations

import hashlib
import io
import os
import zipfile
from pathlib import Path

import numpy as np

from ..io.atomic import atomic_write_bytes, atomic_write_json

__all__ = ["write_shard", "load_split", "write_json_atomic"]

_EPOCH = (1980, 1, 1, 0, 0, 0)


def write_shard(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> str:
    """Write ``arrays`` as an uncompressed ``.npz`` with fixed member timestamps; return its sha256."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
        for name in sorted(arrays):
            member = io.BytesIO()
            np.lib.format.write_array(member, np.ascontiguousarray(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_EPOCH)
            info.external_attr = 0o644 << 16
            zf.writestr(info, member.getvalue())
    atomic_write_bytes(path, buf.getvalue())
    return hashlib.sha256(buf.getvalue()).hexdigest()


def write_json_atomic(path: str | os.PathLike, obj) -> None:
    """Write ``obj`` as indented JSON with sorted keys (the data set's manifest and summary) to ``path``:
    :func:`simulator.io.atomic.atomic_write_json`."""
    atomic_write_json(path, obj, indent=2, sort_keys=True)


def load_split(directory: str | os.PathLike, split: str, verify: bool = True) -> dict[str, np.ndarray]:
    """Concatenate the shards of ``split`` listed in ``directory/manifest.json``.

    Only the files the manifest lists are read, and (``verify``, the default) each file's sha256 is
    checked against the manifest before its arrays are used; an unfinished data set (``"complete":
    false``) is refused (:mod:`simulator.dataset.manifest`). ``verify=False`` skips the checksums only.

    Raises
    ------
    simulator.errors.InputError
        Naming the folder, the manifest or the shard at fault (a ``ValueError``).
    """
    from .manifest import load_shard, read_manifest, split_entries

    directory = Path(directory)
    manifest = read_manifest(directory)
    parts: dict[str, list[np.ndarray]] = {}
    for entry in split_entries(manifest, split, directory):
        if verify:
            arrays = load_shard(directory, entry)
        else:
            with np.load(directory / entry["name"], allow_pickle=False) as z:
                arrays = {key: z[key] for key in z.files}
        for key, value in arrays.items():
            parts.setdefault(key, []).append(value)
    return {k: np.concatenate(v) for k, v in parts.items()}
