"""The data set's ``manifest.json`` as the source of truth: reading and verifying it, and writing a data set
so that no reader ever uses an unfinished, stale or foreign file.

Reading (:func:`read_manifest`, :func:`load_shard`, :func:`verified_paths`): a loader uses only the files
the manifest lists, and checks each file's SHA-256 against ``files[].sha256`` before it uses the bytes.
A manifest whose ``complete`` field is ``false`` belongs to a generation that has not finished (or was
killed) and is refused, as is any file that is missing or whose checksum differs; every error names the
file. Manifests written before the ``complete`` field existed carry no such field; their files are still
checked one by one.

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
import re
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ChecksumError, InputError, RefusedError
from ..io.atomic import remove_partials
from .shards import write_json_atomic

__all__ = ["MANIFEST_NAME", "SUMMARY_NAME", "FORMAT", "SHARD_PATTERN", "read_manifest", "split_entries",
           "read_verified", "load_shard", "verified_paths", "verify_dataset", "dataset_identity",
           "prepare_folder", "begin", "finish", "write_json_atomic", "write_manifest"]

MANIFEST_NAME = "manifest.json"
SUMMARY_NAME = "summary.json"
FORMAT = "doublespot-dataset/1"
SHARD_PATTERN = re.compile(r"^(train|val|test)-\d{3,}\.npz$")
"""Names of shard files (``train-000.npz``); only such files are ever deleted by a writer."""

_SPLITS = ("train", "val", "test")
_HEX = re.compile(r"^[0-9a-f]{64}$")


def _load_json(path: Path) -> Any:
    try:
        return json.loads(path.read_bytes())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InputError(f"{str(path)!r} is not readable JSON ({error}): not a data set manifest; "
                         "regenerate the data set") from None


def _check_entries(files: Any, path: Path) -> list[dict]:
    if not isinstance(files, list):
        raise InputError(f"{str(path)!r}: 'files' must be a list of shard records, got {type(files).__name__}")
    for k, entry in enumerate(files):
        where = f"{str(path)!r}: files[{k}]"
        if not isinstance(entry, dict):
            raise InputError(f"{where} is not a shard record")
        name = entry.get("name")
        if not isinstance(name, str) or not SHARD_PATTERN.match(name):
            raise InputError(f"{where}.name = {name!r}: must be a shard file name like 'train-000.npz'")
        if entry.get("split") not in _SPLITS or not name.startswith(f"{entry.get('split')}-"):
            raise InputError(f"{where}.split = {entry.get('split')!r}: must be the split of {name!r}")
        n = entry.get("n")
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise InputError(f"{where}.n = {n!r}: must be a sample count >= 0")
        sha = entry.get("sha256")
        if not isinstance(sha, str) or not _HEX.match(sha):
            raise InputError(f"{where}.sha256 = {sha!r}: must be 64 lower-case hex digits")
    return files


def read_manifest(directory: str | os.PathLike) -> dict:
    """The checked ``manifest.json`` of a data set folder.

    Raises
    ------
    InputError
        Naming the folder or file when the folder or its manifest is missing, the manifest is not a data
        set's, its ``complete`` field is ``false`` (generation not finished), or a ``files`` record is
        malformed.
    """
    directory = Path(directory)
    if not directory.is_dir():
        what = "is not a folder" if directory.exists() else "does not exist"
        raise InputError(f"data set folder {str(directory)!r} {what} (make one with `doublespot dataset`)")
    path = directory / MANIFEST_NAME
    if not path.is_file():
        raise InputError(f"{str(directory)!r} holds no {MANIFEST_NAME} (not a data set folder; make one with "
                         "`doublespot dataset`)")
    manifest = _load_json(path)
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        found = manifest.get("format") if isinstance(manifest, dict) else type(manifest).__name__
        raise InputError(f"{str(path)!r}: format {found!r}, expected {FORMAT!r} (not a data set manifest)")
    complete = manifest.get("complete", True)
    if complete is not True:
        raise InputError(f"{str(path)!r}: complete = {json.dumps(complete)}: the generation of this data set did "
                         "not finish (interrupted or still running); run the same command again to regenerate "
                         "it, or use another folder")
    _check_entries(manifest.get("files"), path)
    return manifest


def split_entries(manifest: dict, split: str, directory: str | os.PathLike = "") -> list[dict]:
    """The ``files`` records of ``split``, in manifest order; raises naming ``split`` if it has none."""
    entries = [f for f in manifest["files"] if f["split"] == split]
    if not entries:
        present = sorted({f["split"] for f in manifest["files"]})
        raise InputError(f"split = {split!r}: data set {str(directory)!r} has no shard of it "
                         f"(its splits: {', '.join(present) or 'none'})")
    return entries


def read_verified(directory: str | os.PathLike, entry: dict) -> bytes:
    """The bytes of the shard ``entry`` names, after checking them against its ``sha256``.

    Raises
    ------
    InputError
        Naming the file when it is missing or not a file.
    ChecksumError
        Naming the file when its SHA-256 differs from the manifest's.
    """
    path = Path(directory) / entry["name"]
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{str(path)!r} is listed in {MANIFEST_NAME} but missing: regenerate the data set") from None
    except IsADirectoryError:
        raise InputError(f"{str(path)!r} is listed in {MANIFEST_NAME} as a shard but is a folder") from None
    digest = hashlib.sha256(data).hexdigest()
    if digest != entry["sha256"]:
        raise ChecksumError(f"{str(path)!r}: sha256 {digest[:16]}... differs from {entry['sha256'][:16]}... in "
                            f"{MANIFEST_NAME}: the shard was changed, truncated or belongs to another data set; "
                            "regenerate the data set")
    return data


def load_shard(directory: str | os.PathLike, entry: dict) -> dict[str, np.ndarray]:
    """The arrays of a verified shard (:func:`read_verified`); its ``index`` must hold ``entry["n"]`` samples."""
    path = Path(directory) / entry["name"]
    data = read_verified(directory, entry)
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {key: z[key] for key in z.files}
    except (ValueError, OSError, EOFError) as error:  # checksum right, content not an npz: a bad writer
        raise InputError(f"{str(path)!r} is not a readable .npz shard ({error})") from None
    if "index" in arrays and len(arrays["index"]) != entry["n"]:
        raise InputError(f"{str(path)!r} holds {len(arrays['index'])} samples, {MANIFEST_NAME} says n = {entry['n']}")
    return arrays


def verified_paths(directory: str | os.PathLike, split: str) -> list[Path]:
    """Paths of the shards of ``split`` the manifest lists, each checked against its SHA-256 first."""
    directory = Path(directory)
    manifest = read_manifest(directory)
    paths = []
    for entry in split_entries(manifest, split, directory):
        read_verified(directory, entry)
        paths.append(directory / entry["name"])
    return paths


def verify_dataset(directory: str | os.PathLike, splits: tuple[str, ...] | None = None) -> dict:
    """Check the manifest and every listed shard (of ``splits``, default all); return the manifest."""
    manifest = read_manifest(directory)
    for entry in manifest["files"]:
        if splits is None or entry["split"] in splits:
            read_verified(directory, entry)
    for split in splits or ():
        split_entries(manifest, split, directory)
    return manifest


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
    final = {**manifest, "complete": True}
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
    write_json_atomic(directory / MANIFEST_NAME, manifest)
    return manifest
