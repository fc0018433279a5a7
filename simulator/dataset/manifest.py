"""The data set's ``manifest.json`` as the source of truth: reading and verifying it, and writing a data set
so that no reader ever uses an unfinished, stale or foreign file.

Reading (:meth:`simulator.dataset.model.Dataset.open`, the one reader; :func:`read_manifest`,
:func:`load_shard`, :func:`verified_paths` and the other reading functions here are thin wrappers over
it, kept for their callers): a loader uses only the files the manifest lists, and checks each file's
SHA-256 against ``files[].sha256`` before it uses the bytes. A manifest whose ``complete`` field is
``false`` belongs to a generation that has not finished (or was killed) and is refused, as is any file
that is missing or whose checksum differs; every error names the file. Manifests written before the
``complete`` field existed carry no such field; their files are still checked one by one.

Writing (:func:`prepare_folder`, :func:`begin`, :func:`finish`), used by ``doublespot dataset`` and
``doublespot dataset-from-campaign``:

1. :func:`prepare_folder`, before any long work, refuses a folder that holds another data set (another
   configuration, seed, software version or source campaigns; named in the error), shard files without
   a manifest, or a ``manifest.json`` that is not a data set's (a campaign folder, say); nothing is
   changed then. A folder holding *this* data set (a finished or an interrupted run of the same
   command) is regenerated in place.
2. :func:`begin`, just before the first shard is written, deletes another data set's files when
   ``overwrite`` was given (its listed files, every shard file and its summary; nothing else), then
   writes the manifest with ``"complete": false`` and no files and deletes the old ``summary.json``:
   from then until :func:`finish` every loader refuses the folder.
3. :func:`finish` writes the final manifest with ``"complete": true`` (a constant: the same seed still
   gives the same bytes), then deletes every ``{split}-NNN.npz`` the manifest does not list, so no stale
   shard of an earlier, larger data set stays beside it.
"""
from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from ..errors import InputError, RefusedError
from ..io.atomic import remove_partials
from ..records import describe
from .model import (
    FORMAT,
    MANIFEST_NAME,
    SHARD_PATTERN,
    SPLIT_NAMES,
    Dataset,
    DatasetManifest,
    ShardEntry,
    load_shard_arrays,
    read_shard_bytes,
)
from .shards import write_json_atomic

__all__ = ["MANIFEST_NAME", "SUMMARY_NAME", "FORMAT", "SHARD_PATTERN", "read_manifest", "split_entries",
           "read_verified", "load_shard", "verified_paths", "verify_dataset", "dataset_identity",
           "prepare_folder", "begin", "finish", "write_json_atomic", "write_manifest", "Dataset", "DatasetManifest",
           "ShardEntry"]

SUMMARY_NAME = "summary.json"
_SPLITS = SPLIT_NAMES


def _entry(entry: ShardEntry | dict, directory: str | os.PathLike) -> ShardEntry:
    if isinstance(entry, ShardEntry):
        return entry
    try:
        return ShardEntry.model_validate(entry)
    except ValidationError as error:
        raise InputError(f"{str(Path(directory) / MANIFEST_NAME)!r}: shard record {describe(error)}") from None


def read_manifest(directory: str | os.PathLike) -> dict:
    """The checked ``manifest.json`` of a data set folder, as a dict (:meth:`Dataset.open`; its
    :class:`DatasetManifest` as :meth:`~DatasetManifest.to_dict`).

    Raises
    ------
    InputError
        Naming the folder or file when the folder or its manifest is missing, the manifest is not a data
        set's, its ``complete`` field is ``false`` (generation not finished), or a ``files`` record is
        malformed.
    """
    return Dataset.open(directory).manifest.to_dict()


def split_entries(manifest: dict | DatasetManifest, split: str, directory: str | os.PathLike = "") -> list[dict]:
    """The ``files`` records of ``split``, in manifest order; raises naming ``split`` if it has none."""
    files = manifest.to_dict()["files"] if isinstance(manifest, DatasetManifest) else manifest["files"]
    entries = [f for f in files if f["split"] == split]
    if not entries:
        present = sorted({f["split"] for f in files})
        raise InputError(f"split = {split!r}: data set {str(directory)!r} has no shard of it "
                         f"(its splits: {', '.join(present) or 'none'})")
    return entries


def read_verified(directory: str | os.PathLike, entry: ShardEntry | dict) -> bytes:
    """The bytes of the shard ``entry`` names, after checking them against its ``sha256``
    (:func:`simulator.dataset.model.read_shard_bytes`).

    Raises
    ------
    InputError
        Naming the file when it is missing or not a file.
    ChecksumError
        Naming the file when its SHA-256 differs from the manifest's.
    """
    return read_shard_bytes(directory, _entry(entry, directory))


def load_shard(directory: str | os.PathLike, entry: ShardEntry | dict) -> dict[str, np.ndarray]:
    """The arrays of a verified shard (:func:`read_verified`); its ``index`` must hold ``entry["n"]`` samples."""
    return load_shard_arrays(directory, _entry(entry, directory))


def verified_paths(directory: str | os.PathLike, split: str) -> list[Path]:
    """Paths of the shards of ``split`` the manifest lists, each checked against its SHA-256 first."""
    return Dataset.open(directory).verified_paths(split)


def verify_dataset(directory: str | os.PathLike, splits: tuple[str, ...] | None = None) -> dict:
    """Check the manifest and every listed shard (of ``splits``, default all); return the manifest."""
    return Dataset.open(directory).verify(splits).manifest.to_dict()


# ---------------------------------------------------------------------------------------------------
# Writing


def dataset_identity(manifest: dict) -> dict:
    """What makes two manifests the same data set: format, source, software version, seed, the
    configuration (``config`` or ``conversion``) and, for a set cut from campaigns, each campaign's scene
    hash, seed and manifest SHA-256."""
    campaigns = [[c.get("scene_hash"), c.get("seed"), c.get("manifest_sha256")]
                 for c in manifest.get("campaigns", []) if isinstance(c, dict)]
    return {"format": manifest.get("format"), "source": manifest.get("source", "synthetic"),
            "software_version": manifest.get("software_version"), "seed": manifest.get("seed"),
            "config": manifest.get("config"), "conversion": manifest.get("conversion"), "campaigns": campaigns}


def _describe(manifest: dict) -> str:
    parts = [f"{manifest.get('source', 'synthetic')} data set"]
    if manifest.get("n") is not None:
        parts.append(f"n = {manifest.get('n')}")
    parts.append(f"seed = {manifest.get('seed')}")
    if manifest.get("complete") is False:
        parts.append("unfinished")
    return ", ".join(parts)


def _shards(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if SHARD_PATTERN.match(p.name) and p.is_file())


def _held(out: Path, stub: dict) -> tuple[dict | None, list[Path], bool]:
    """What ``out`` holds: its data set manifest (or None), its shard files, and whether that data set is
    the one ``stub`` describes. Raises :class:`RefusedError` for a ``manifest.json`` that is not a data set's."""
    path = out / MANIFEST_NAME
    old = None
    if path.exists():
        try:
            old = json.loads(path.read_bytes())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            old = None
        if not isinstance(old, dict) or old.get("format") != FORMAT:
            raise RefusedError(f"output folder {str(out)!r} holds a {MANIFEST_NAME} that is not a data set's (a "
                               "campaign folder?); nothing was changed: use another folder")
    same = old is not None and dataset_identity(old) == dataset_identity(stub)
    return old, _shards(out), same


def prepare_folder(out_dir: str | os.PathLike, stub: dict, overwrite: bool = False) -> Path:
    """Check that ``out_dir`` may receive the data set described by ``stub`` (module notes, step 1); create
    it if needed. Nothing is deleted here (:func:`begin` does that), so a writer can check its folder
    before any long work and still leave everything in place if that work fails.

    Raises
    ------
    RefusedError
        Naming the folder and what it holds, when it holds another data set or stray shards and
        ``overwrite`` is false, or a ``manifest.json`` that is not a data set's (never overwritten).
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise RefusedError(f"output folder {str(out)!r} is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    old, stray, same = _held(out, stub)
    if same or (old is None and not stray) or overwrite:
        return out
    if old is not None:
        differs = ", ".join(k for k, v in dataset_identity(old).items() if dataset_identity(stub)[k] != v)
        held = f"another data set ({_describe(old)}; {MANIFEST_NAME} differs in {differs})"
    else:
        held = (f"shard files without a manifest ({', '.join(p.name for p in stray[:3])}"
                f"{', ...' if len(stray) > 3 else ''})")
    raise RefusedError(f"output folder {str(out)!r} holds {held}; nothing was changed: use another folder, or pass "
                       "--overwrite to delete that data set first")


def begin(out_dir: str | os.PathLike, stub: dict, overwrite: bool = False) -> None:
    """Mark the folder's data set unfinished before any shard is written (module notes, step 2).

    With ``overwrite``, another data set found there (its listed files, every shard file, its summary and
    manifest) is deleted first; without it the folder is checked again as by :func:`prepare_folder`.
    """
    out = prepare_folder(out_dir, stub, overwrite)
    old, stray, same = _held(out, stub)
    if not same and (old is not None or stray):
        listed = [f.get("name") for f in (old or {}).get("files", []) if isinstance(f, dict)]
        for name in {*listed, *(p.name for p in stray), SUMMARY_NAME}:
            if isinstance(name, str) and (SHARD_PATTERN.match(name) or name == SUMMARY_NAME):
                with contextlib.suppress(FileNotFoundError):
                    (out / name).unlink()
    remove_partials(out)
    write_json_atomic(out / MANIFEST_NAME, {**stub, "complete": False, "files": []})
    with contextlib.suppress(FileNotFoundError):
        (out / SUMMARY_NAME).unlink()


def finish(out_dir: str | os.PathLike, manifest: dict) -> dict:
    """Write the final manifest (``"complete": true``) and delete unlisted shards (module notes, step 3)."""
    out = Path(out_dir)
    final = DatasetManifest.from_dict({**manifest, "complete": True}, out / MANIFEST_NAME).to_dict()
    write_json_atomic(out / MANIFEST_NAME, final)
    listed = {f["name"] for f in final["files"]}
    for path in _shards(out):
        if path.name not in listed:
            with contextlib.suppress(FileNotFoundError):
                path.unlink()
    return final


def write_manifest(directory: str | os.PathLike, fields: dict | None = None) -> dict:
    """Write a finished ``manifest.json`` listing every ``{split}-NNN.npz`` shard in ``directory`` (sorted),
    with its sample count and SHA-256, plus ``fields``; return it.

    For shards made by other means than :func:`simulator.dataset.generate` (tests, external tools): the
    folder then reads like any data set and every loader checks the files against it.
    """
    directory = Path(directory)
    files = []
    for path in _shards(directory):
        data = path.read_bytes()
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            n = len(z["index"]) if "index" in z.files else len(z[z.files[0]])
        files.append({"name": path.name, "split": path.name.split("-")[0], "n": int(n),
                      "sha256": hashlib.sha256(data).hexdigest()})
    manifest = {"format": FORMAT, **(fields or {}), "complete": True, "files": files}
    manifest = DatasetManifest.from_dict(manifest, directory / MANIFEST_NAME).to_dict()
    write_json_atomic(directory / MANIFEST_NAME, manifest)
    return manifest
