"""The data set's ``manifest.json`` as a typed record, and :class:`Dataset`, its one reader.

:class:`DatasetManifest` types the fields a loader relies on (``format``, ``complete``, ``files`` with
their :class:`ShardEntry` records, and the identity fields) and keeps every other key as written, so
``DatasetManifest.from_dict(d).to_dict() == d`` and :meth:`DatasetManifest.to_json` gives the bytes of
the file it was read from (floats bit for bit). :meth:`Dataset.open` reads and checks a data set folder:
the folder and its manifest exist, the manifest is a data set's, its generation finished
(``complete``), its file records are well formed; each shard is then checked against its SHA-256 when
it is used (:meth:`Dataset.read_verified`, :meth:`Dataset.load_shard`, :meth:`Dataset.verified_paths`).
Every failure is an :class:`~simulator.errors.InputError` (or :class:`~simulator.errors.ChecksumError`)
naming the file and the field.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from pydantic import ValidationInfo, field_validator

from ..errors import ChecksumError, InputError
from ..records import SHA256_HEX, Record, checked

__all__ = ["MANIFEST_NAME", "FORMAT", "SHARD_PATTERN", "SPLIT_NAMES", "ShardEntry", "DatasetManifest", "Dataset",
           "manifest_json", "read_shard_bytes",
           "load_shard_arrays"]

MANIFEST_NAME = "manifest.json"
FORMAT = "doublespot-dataset/1"
SHARD_PATTERN = re.compile(r"^(train|val|test)-\d{3,}\.npz$")
"""Names of shard files (``train-000.npz``); only such files are ever deleted by a writer."""
SPLIT_NAMES = ("train", "val", "test")


def _is_count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


ShardName = checked(str, lambda v: isinstance(v, str) and bool(SHARD_PATTERN.match(v)),
                    "must be a shard file name like 'train-000.npz'")
Count = checked(int, _is_count, "must be a sample count >= 0")
Sha256 = checked(str, lambda v: isinstance(v, str) and bool(SHA256_HEX.match(v)), "must be 64 lower-case hex digits")


def manifest_json(manifest: dict[str, Any]) -> bytes:
    """The bytes of ``manifest.json`` for ``manifest``: indented JSON with sorted keys and a final newline
    (the same seed gives the same bytes)."""
    return (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode()


class ShardEntry(Record):
    """One ``files[]`` record: a shard file of one split, its sample count and SHA-256."""

    name: ShardName
    split: str
    n: Count
    sha256: Sha256

    @field_validator("split", mode="before")
    @classmethod
    def _split_of_name(cls, value: Any, info: ValidationInfo) -> Any:
        name = info.data.get("name")
        if value not in SPLIT_NAMES or (isinstance(name, str) and not name.startswith(f"{value}-")):
            raise ValueError(f"must be the split of {name!r}")
        return value


class DatasetManifest(Record):
    """A data set's ``manifest.json`` (written by ``doublespot dataset`` or ``doublespot dataset-from-campaign``).

    Only the fields below are typed; every other key (``split_sizes``, ``units``, ``skipped``, ...) is kept
    as written. ``complete`` is absent in manifests written before it existed (read as ``True``).
    """

    KIND: ClassVar[str] = "a data set manifest"

    format: checked(str, lambda v: v == FORMAT, f"must be {FORMAT!r} (not a data set manifest)")
    complete: checked(bool, lambda v: isinstance(v, bool), "must be true or false") = True
    files: checked(list[ShardEntry], lambda v: isinstance(v, list), "must be a list of shard records")
    source: str = "synthetic"
    software_version: str | None = None
    seed: checked(int, _is_count, "must be an integer >= 0") | None = None
    n: Count | None = None
    config: dict[str, Any] | None = None
    conversion: dict[str, Any] | None = None
    campaigns: list[dict[str, Any]] | None = None

    @classmethod
    def from_dict(cls, data: Any, source: str | os.PathLike = MANIFEST_NAME) -> DatasetManifest:
        """Validate parsed manifest ``data``.

        Raises
        ------
        InputError
            ``'SOURCE': field = value: reason`` for every bad field (``files[0].sha256 = 'xyz': ...``).
        """
        return cls.parse(data, repr(str(source)))

    def to_json(self) -> bytes:
        """The manifest's file bytes (:func:`manifest_json` of :meth:`to_dict`)."""
        return manifest_json(self.to_dict())

    def entries(self, split: str | None = None) -> list[ShardEntry]:
        """The ``files`` records of ``split`` (all when ``None``), in manifest order."""
        return [f for f in self.files if split is None or f.split == split]

    @property
    def splits(self) -> list[str]:
        """The splits that have at least one shard, sorted."""
        return sorted({f.split for f in self.files})

    def generator_settings(self) -> dict[str, Any]:
        """The generator's settings: ``config`` (``doublespot dataset``), else a top-level ``optics``
        mapping if present, else ``{}`` (a set cut from campaign frames has no ``config``)."""
        extra = self.model_extra or {}
        return dict(self.config or extra.get("optics") or {})


@dataclass(frozen=True)
class Dataset:
    """A data set folder whose manifest was read and checked (:meth:`open`).

    Attributes
    ----------
    directory : Path
    manifest : DatasetManifest
    manifest_sha256 : str
        SHA-256 of the ``manifest.json`` bytes (identifies the data set in checkpoints).
    """

    directory: Path
    manifest: DatasetManifest = field(repr=False)
    manifest_sha256: str

    @classmethod
    def open(cls, directory: str | os.PathLike) -> Dataset:
        """Read and check the data set in ``directory``.

        Raises
        ------
        InputError
            Naming the folder or file when the folder or its manifest is missing, the manifest is not
            readable JSON or not a data set's, its ``complete`` field is not ``true`` (generation not
            finished), or a field (a ``files`` record, say) is malformed.
        """
        directory = Path(directory)
        if not directory.is_dir():
            what = "is not a folder" if directory.exists() else "does not exist"
            raise InputError(f"data set folder {str(directory)!r} {what} (make one with `doublespot dataset`)")
        path = directory / MANIFEST_NAME
        if not path.is_file():
            raise InputError(f"{str(directory)!r} holds no {MANIFEST_NAME} (not a data set folder; make one with "
                             "`doublespot dataset`)")
        data = path.read_bytes()
        try:
            raw = json.loads(data)
        except (UnicodeDecodeError, json.JSONDecodeError) as error:
            raise InputError(f"{str(path)!r} is not readable JSON ({error}): not a data set manifest; "
                             "regenerate the data set") from None
        if not isinstance(raw, dict) or raw.get("format") != FORMAT:
            found = raw.get("format") if isinstance(raw, dict) else type(raw).__name__
            raise InputError(f"{str(path)!r}: format {found!r}, expected {FORMAT!r} (not a data set manifest)")
        complete = raw.get("complete", True)
        if complete is not True:
            raise InputError(f"{str(path)!r}: complete = {json.dumps(complete)}: the generation of this data set "
                             "did not finish (interrupted or still running); run the same command again to "
                             "regenerate it, or use another folder")
        return cls(directory, DatasetManifest.from_dict(raw, path), hashlib.sha256(data).hexdigest())

    @property
    def manifest_path(self) -> Path:
        return self.directory / MANIFEST_NAME

    def entries(self, split: str) -> list[ShardEntry]:
        """The records of ``split``, in manifest order; raises naming ``split`` if it has none."""
        entries = self.manifest.entries(split)
        if not entries:
            raise InputError(f"split = {split!r}: data set {str(self.directory)!r} has no shard of it "
                             f"(its splits: {', '.join(self.manifest.splits) or 'none'})")
        return entries

    def read_verified(self, entry: ShardEntry) -> bytes:
        """The bytes of the shard ``entry`` names, checked against its ``sha256`` (:func:`read_shard_bytes`)."""
        return read_shard_bytes(self.directory, entry)

    def load_shard(self, entry: ShardEntry) -> dict[str, np.ndarray]:
        """The arrays of a verified shard (:func:`load_shard_arrays`)."""
        return load_shard_arrays(self.directory, entry)

    def verified_paths(self, split: str) -> list[Path]:
        """Paths of the shards of ``split`` the manifest lists, each checked against its SHA-256 first."""
        paths = []
        for entry in self.entries(split):
            self.read_verified(entry)
            paths.append(self.directory / entry.name)
        return paths

    def verify(self, splits: tuple[str, ...] | None = None) -> Dataset:
        """Check every listed shard (of ``splits``, default all) and that each of ``splits`` has one."""
        for entry in self.manifest.files:
            if splits is None or entry.split in splits:
                self.read_verified(entry)
        for split in splits or ():
            self.entries(split)
        return self


def read_shard_bytes(directory: str | os.PathLike, entry: ShardEntry) -> bytes:
    """The bytes of the shard ``entry`` names in ``directory``, after checking them against its ``sha256``.

    Raises
    ------
    InputError
        Naming the file when it is missing or not a file.
    ChecksumError
        Naming the file when its SHA-256 differs from the manifest's.
    """
    path = Path(directory) / entry.name
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{str(path)!r} is listed in {MANIFEST_NAME} but missing: regenerate the data set") from None
    except IsADirectoryError:
        raise InputError(f"{str(path)!r} is listed in {MANIFEST_NAME} as a shard but is a folder") from None
    digest = hashlib.sha256(data).hexdigest()
    if digest != entry.sha256:
        raise ChecksumError(f"{str(path)!r}: sha256 {digest[:16]}... differs from {entry.sha256[:16]}... in "
                            f"{MANIFEST_NAME}: the shard was changed, truncated or belongs to another data set; "
                            "regenerate the data set")
    return data


def load_shard_arrays(directory: str | os.PathLike, entry: ShardEntry) -> dict[str, np.ndarray]:
    """The arrays of a verified shard (:func:`read_shard_bytes`); its ``index`` must hold ``entry.n`` samples."""
    path = Path(directory) / entry.name
    data = read_shard_bytes(directory, entry)
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {key: z[key] for key in z.files}
    except (ValueError, OSError, EOFError) as error:  # checksum right, content not an npz: a bad writer
        raise InputError(f"{str(path)!r} is not a readable .npz shard ({error})") from None
    if "index" in arrays and len(arrays["index"]) != entry.n:
        raise InputError(f"{str(path)!r} holds {len(arrays['index'])} samples, {MANIFEST_NAME} says n = {entry.n}")
    return arrays
