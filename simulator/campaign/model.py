"""The campaign manifest as a typed record, and :class:`Campaign`, the one reader of a campaign folder.

:class:`CampaignManifest` types every field of ``manifest.json`` (schema in
:mod:`simulator.campaign.manifest`) and keeps unknown keys as written, so
``CampaignManifest.from_dict(d).to_dict() == d`` and :meth:`CampaignManifest.to_json` gives the bytes
:meth:`simulator.campaign.manifest.Manifest.save` wrote. :meth:`Campaign.open` reads and checks a folder
and lists the frames its manifest records, by index (:class:`RecordedFrame`); :meth:`Campaign.read_frame`
checks a frame file against its recorded SHA-256 before decoding it
(:func:`simulator.campaign.verified.read_recorded_frame`). Failures are
:class:`~simulator.errors.InputError` naming the folder, the file and the field.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, NamedTuple

import numpy as np

from simulator.errors import InputError
from simulator.io.frame_truth import FrameTruth
from simulator.records import SHA256_HEX, Record, checked

from .manifest import _FORMAT, _FORMAT_VERSION, _PATTERN, MANIFEST_NAME, CampaignIdentity, Manifest

__all__ = ["FrameEntry", "CampaignManifest", "RecordedFrame", "Campaign", "load_manifest"]

_STATUSES = ("running", "interrupted", "complete")


def _is_count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _is_range(value: Any) -> bool:
    return (isinstance(value, list) and len(value) == 2 and all(_is_count(v) for v in value)
            and value[0] <= value[1])


Count = checked(int, _is_count, "must be an integer >= 0")
Text = checked(str, lambda v: isinstance(v, str) and bool(v), "must be a non-empty string")
Sha256 = checked(str, lambda v: isinstance(v, str) and bool(SHA256_HEX.match(v)), "must be 64 lower-case hex digits")
Ranges = checked(list[list[int]], lambda v: isinstance(v, list) and all(_is_range(r) for r in v),
                 "must be a list of [start, stop] frame ranges, 0 <= start <= stop")


class FrameEntry(Record):
    """A finished frame's record: its index, the SHA-256 and size of its file."""

    index: Count
    sha256: Sha256
    bytes: Count


class RecordedFrame(NamedTuple):
    """``(index, file, sha256)`` of a frame the manifest records (a tuple, sortable by index)."""

    index: int
    file: str
    sha256: str


class CampaignManifest(Record):
    """A campaign folder's ``manifest.json``."""

    KIND: ClassVar[str] = "a campaign manifest"

    format: checked(str, lambda v: v == _FORMAT, f"must be {_FORMAT!r} (not a campaign manifest)")
    format_version: checked(int, lambda v: v == _FORMAT_VERSION and not isinstance(v, bool), f"must be {_FORMAT_VERSION}")
    scene_hash: Text
    seed: Count
    software_version: Text
    channel: Text
    compression: Text
    frame_pattern: str = _PATTERN
    requested: Ranges
    n_frames: Count | None = None
    n_done: Count | None = None
    status: checked(str, lambda v: v in _STATUSES, f"must be one of {', '.join(_STATUSES)}")
    frames: dict[str, FrameEntry]

    @classmethod
    def from_dict(cls, data: Any, source: str | os.PathLike = MANIFEST_NAME) -> CampaignManifest:
        """Validate parsed manifest ``data``; raises :class:`InputError` ``'SOURCE': field = value: reason``."""
        return cls.parse(data, repr(str(source)))

    @classmethod
    def from_manifest(cls, manifest: Manifest) -> CampaignManifest:
        """The record of an in-memory :class:`~simulator.campaign.manifest.Manifest`."""
        return cls.from_dict(manifest.to_dict())

    def to_json(self) -> bytes:
        """The file's bytes: indented JSON (one space) with sorted keys and a final newline."""
        return (json.dumps(self.to_dict(), indent=1, sort_keys=True) + "\n").encode()

    @property
    def identity(self) -> CampaignIdentity:
        return CampaignIdentity(self.scene_hash, self.seed, self.software_version, self.channel, self.compression)

    def recorded(self) -> tuple[RecordedFrame, ...]:
        """The recorded frames, by index."""
        return tuple(sorted(RecordedFrame(rec.index, name, rec.sha256) for name, rec in self.frames.items()))

    def to_manifest(self) -> Manifest:
        """The in-memory :class:`~simulator.campaign.manifest.Manifest` a campaign run updates."""
        frames = {name: rec.to_dict() for name, rec in self.frames.items()}
        return Manifest(self.identity, [list(r) for r in self.requested], frames, self.status)


def load_manifest(path: str | os.PathLike, what: str = "") -> tuple[CampaignManifest, bytes]:
    """The checked record of the campaign manifest at ``path`` and the file's bytes.

    Raises
    ------
    InputError
        Naming the file (after ``what``, when given) when it is not readable JSON, not a campaign
        manifest (format and version named), or a field is malformed.
    """
    path = Path(path)
    lead = f"{what} " if what else ""
    data = path.read_bytes()
    try:
        raw = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InputError(f"{lead}{str(path)!r} is not readable JSON ({error}): not a campaign manifest") from None
    if not isinstance(raw, dict) or raw.get("format") != _FORMAT or raw.get("format_version") != _FORMAT_VERSION:
        found = (raw.get("format"), raw.get("format_version")) if isinstance(raw, dict) else (type(raw).__name__, None)
        raise InputError(f"{lead}{str(path)!r}: format {found[0]!r} version {found[1]!r}, expected {_FORMAT!r} version "
                         f"{_FORMAT_VERSION} (not a campaign manifest: a folder written by doublespot render)")
    try:
        return CampaignManifest.from_dict(raw, path), data
    except InputError as error:
        raise InputError(f"{lead}{error}") from None


@dataclass(frozen=True)
class Campaign:
    """A campaign folder whose manifest was read and checked (:meth:`open`).

    Attributes
    ----------
    folder : Path
    manifest : CampaignManifest
    manifest_sha256 : str
        SHA-256 of the ``manifest.json`` bytes.
    frames : tuple of RecordedFrame
        The frames the manifest records, by index (at least one).
    """

    folder: Path
    manifest: CampaignManifest = field(repr=False)
    manifest_sha256: str
    frames: tuple[RecordedFrame, ...] = field(repr=False)

    @classmethod
    def open(cls, folder: str | os.PathLike, what: str = "campaign folder") -> Campaign:
        """Read and check the campaign in ``folder``.

        Raises
        ------
        InputError
            Naming the folder (after ``what``, the argument it came from) when it is not a folder, has no
            manifest or its manifest records no frame; naming the manifest and the field when the
            manifest is not a campaign's or is malformed.
        """
        folder = Path(folder)
        if not folder.is_dir():
            raise InputError(f"{what} {str(folder)!r} {'is not a folder' if folder.exists() else 'does not exist'}")
        path = folder / MANIFEST_NAME
        if not path.is_file():
            raise InputError(f"{what} {str(folder)!r} has no {MANIFEST_NAME} (not a campaign folder)")
        manifest, data = load_manifest(path, what)
        frames = manifest.recorded()
        if not frames:
            raise InputError(f"{what} {str(folder)!r} records no finished frame in its {MANIFEST_NAME}")
        return cls(folder, manifest, hashlib.sha256(data).hexdigest(), frames)

    @property
    def identity(self) -> CampaignIdentity:
        return self.manifest.identity

    def read_frame(self, frame: RecordedFrame, channel: str | None = None) -> tuple[np.ndarray, FrameTruth]:
        """``(image, truth)`` of a recorded frame, after checking its file against the recorded SHA-256
        (:func:`simulator.campaign.verified.read_recorded_frame`); the truth typed
        (:class:`~simulator.io.frame_truth.FrameTruth`, values bit for bit as in the header).

        Raises
        ------
        simulator.campaign.verified.BadFrameError
            Naming the file when it is missing, differs from its SHA-256, cannot be read or its truth
            is malformed.
        """
        from simulator.io import FrameFormatError
        from simulator.io.exr import typed_truth

        from .verified import BadFrameError, read_recorded_frame

        image, truth = read_recorded_frame(self.folder, frame.file, frame.sha256, channel)
        try:
            return image, typed_truth(truth, self.folder / frame.file)
        except FrameFormatError as error:
            raise BadFrameError(str(error), self.folder / frame.file) from None

    def scene_file(self, scenes_dir: str | os.PathLike = "scenes", argument: str = "CAMPAIGN_DIR") -> Path:
        """``scenes_dir/<scene_name>.toml`` of the scene its first frame was rendered from
        (:func:`simulator.campaign.verified.scene_file_of`)."""
        from .verified import scene_file_of

        return scene_file_of(self.folder, self.frames[0].file, scenes_dir, argument)

