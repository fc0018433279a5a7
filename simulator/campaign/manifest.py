"""The campaign manifest: which campaign a folder holds and which frames are done, with checksums.

``DIR/manifest.json`` is written atomically after every finished frame::

    {
      "format": "doublespot.campaign", "format_version": 1,
      "scene_hash": str, "seed": int, "software_version": str,
      "channel": str, "compression": str,          # how the frames are stored
      "frame_pattern": "frame_{index:06d}.exr",
      "requested": [[start, stop], ...],           # half-open index ranges asked for so far, merged
      "n_frames": int,                             # number of requested frames
      "n_done": int,                               # requested frames whose file is recorded
      "status": "running" | "interrupted" | "complete",
      "frames": {"frame_000000.exr": {"index": 0, "sha256": hex, "bytes": int}, ...}
    }

The identity fields (scene hash, seed, software version, channel, compression) tie the folder to one
campaign: a run with any other identity is refused (:class:`CampaignMismatchError`), so two campaigns
never mix in one folder.
"""
from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from simulator.errors import RefusedError
from simulator.io.atomic import atomic_write_bytes, file_sha256

__all__ = [
    "MANIFEST_NAME",
    "MAX_FRAMES",
    "CampaignIdentity",
    "CampaignMismatchError",
    "ForeignFileError",
    "FrameRecord",
    "Manifest",
    "file_sha256",
    "frame_name",
]

MANIFEST_NAME = "manifest.json"
MAX_FRAMES = 1_000_000
_FORMAT = "doublespot.campaign"
_FORMAT_VERSION = 1
_PATTERN = "frame_{index:06d}.exr"


class CampaignMismatchError(RefusedError):
    """A folder already holds (part of) a campaign with another identity."""


class ForeignFileError(RefusedError, FileExistsError):
    """A file no doublespot campaign wrote holds a frame's name; it is never overwritten or deleted."""


def frame_name(index: int) -> str:
    """File name of frame ``index``: ``frame_XXXXXX.exr`` with six digits, 0 <= index < 1_000_000."""
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < MAX_FRAMES:
        raise ValueError(f"frame index={index!r} must be an int in [0, {MAX_FRAMES})")
    return _PATTERN.format(index=index)


@dataclass(frozen=True)
class CampaignIdentity:
    """What makes two runs the same campaign: frames of equal identity and index are identical files."""

    scene_hash: str
    seed: int
    software_version: str
    channel: str
    compression: str


@dataclass(frozen=True)
class FrameRecord:
    """A finished frame: index, file name (relative to the campaign folder), SHA-256 and size."""

    index: int
    file: str
    sha256: str
    bytes: int


def _merge(ranges: list[list[int]]) -> list[list[int]]:
    merged: list[list[int]] = []
    for lo, hi in sorted(ranges):
        if merged and lo <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], hi)
        else:
            merged.append([lo, hi])
    return merged


class Manifest:
    """In-memory manifest of one campaign folder; :meth:`save` writes it atomically."""

    def __init__(self, identity: CampaignIdentity, requested: list[list[int]] | None = None,
                 frames: dict[str, dict[str, Any]] | None = None, status: str = "running") -> None:
        self.identity = identity
        self.requested = _merge(requested or [])
        self.frames: dict[str, dict[str, Any]] = dict(frames or {})
        self.status = status

    @classmethod
    def load(cls, folder: str | os.PathLike) -> Manifest | None:
        """Read ``folder/manifest.json``; ``None`` if there is none (the typed reading of
        :func:`simulator.campaign.model.load_manifest`).

        Raises
        ------
        simulator.errors.InputError
            A ``ValueError`` naming the file (and the field at fault) if it is not a doublespot campaign
            manifest (it is left untouched).
        """
        from simulator.campaign.model import load_manifest
        from simulator.errors import InputError

        path = Path(folder) / MANIFEST_NAME
        if not path.exists():
            return None
        try:
            return load_manifest(path)[0].to_manifest()
        except InputError as exc:
            raise InputError(f"{exc}: not a readable doublespot campaign manifest; move it away or use another "
                             "folder") from None

    def check_identity(self, identity: CampaignIdentity, folder: str | os.PathLike) -> None:
        """Raise :class:`CampaignMismatchError` if ``identity`` differs from this manifest's."""
        ours, theirs = asdict(self.identity), asdict(identity)
        diff = {key: (ours[key], theirs[key]) for key in ours if ours[key] != theirs[key]}
        if diff:
            details = ", ".join(f"{key}: folder has {a!r}, run has {b!r}" for key, (a, b) in diff.items())
            raise CampaignMismatchError(
                f"{os.fspath(folder)!r} holds another campaign ({details}); nothing was changed. "
                "Use a new folder for this campaign.")

    def request(self, start: int, stop: int) -> None:
        """Add the half-open frame range ``[start, stop)`` to the requested frames."""
        self.requested = _merge(self.requested + [[start, stop]])

    def requested_indices(self) -> list[int]:
        """All requested frame indices, ascending."""
        return [i for lo, hi in self.requested for i in range(lo, hi)]

    def record(self, frame: FrameRecord) -> None:
        """Mark ``frame`` done."""
        self.frames[frame.file] = {"index": frame.index, "sha256": frame.sha256, "bytes": frame.bytes}

    def forget(self, file: str) -> None:
        """Drop the entry of ``file`` (its file is missing or corrupt and will be redone)."""
        self.frames.pop(file, None)

    def n_done(self) -> int:
        """Number of requested frames that have an entry."""
        return sum(frame_name(i) in self.frames for i in self.requested_indices())

    def to_dict(self) -> dict[str, Any]:
        """The manifest as JSON-ready data (schema in the module docstring)."""
        return {
            "format": _FORMAT,
            "format_version": _FORMAT_VERSION,
            **asdict(self.identity),
            "frame_pattern": _PATTERN,
            "requested": self.requested,
            "n_frames": sum(hi - lo for lo, hi in self.requested),
            "n_done": self.n_done(),
            "status": self.status,
            "frames": self.frames,
        }

    def save(self, folder: str | os.PathLike) -> None:
        """Write ``folder/manifest.json`` atomically (sorted keys, so equal manifests are equal bytes)."""
        text = json.dumps(self.to_dict(), indent=1, sort_keys=True) + "\n"
        atomic_write_bytes(Path(folder) / MANIFEST_NAME, text.encode())
