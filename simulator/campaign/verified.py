"""Reading a campaign's frames as its manifest records them, each checked against its SHA-256 as it is read.

Consumers of a campaign folder (``doublespot spacing``, ``doublespot dataset-from-campaign``) open it with
:meth:`simulator.campaign.model.Campaign.open` and use only the frames ``manifest.json`` records, in index
order, and :func:`read_recorded_frame` compares each file with the SHA-256 recorded when it was rendered
(:func:`simulator.campaign.manifest.file_sha256`, the helper :func:`simulator.campaign.verify_campaign`
uses) before decoding it. A missing, changed, truncated or unreadable frame raises :class:`BadFrameError`
naming the file; a caller that was asked to skip bad
frames catches it and counts the frame.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from simulator.campaign.manifest import MANIFEST_NAME, Manifest, file_sha256
from simulator.campaign.model import Campaign, RecordedFrame
from simulator.errors import InputError

__all__ = ["BadFrameError", "RecordedFrame", "recorded_frames", "read_recorded_frame", "scene_file_of"]


class BadFrameError(InputError):
    """A recorded frame is missing, differs from its recorded SHA-256, or cannot be decoded."""

    def __init__(self, message: str, path: str | os.PathLike) -> None:
        super().__init__(message)
        self.path = Path(path)


def recorded_frames(folder: str | os.PathLike, what: str = "campaign folder") -> tuple[Manifest, list[RecordedFrame]]:
    """The manifest of a campaign folder and its recorded frames, by index (:meth:`Campaign.open
    <simulator.campaign.model.Campaign.open>`, the one reader, as the in-memory manifest and a list).

    Raises
    ------
    InputError
        Naming the folder when it has no manifest or the manifest records no frame (``what`` names the
        argument in the message); naming the manifest and the field when it is not a campaign's.
    """
    campaign = Campaign.open(folder, what)
    return campaign.manifest.to_manifest(), list(campaign.frames)


def read_recorded_frame(folder: str | os.PathLike, name: str, sha256: str,
                        channel: str | None = None) -> tuple[Any, dict]:
    """``(image, truth)`` of the recorded frame ``name`` after checking the file against ``sha256``.

    Raises
    ------
    BadFrameError
        Naming the file when it is missing, its SHA-256 differs from the manifest's, or it cannot be read.
    """
    from simulator.io import FrameFormatError, read_frame

    path = Path(folder) / name
    if not path.is_file():
        raise BadFrameError(f"{str(path)!r} is recorded in {MANIFEST_NAME} but missing", path)
    digest = file_sha256(path)
    if digest != sha256:
        raise BadFrameError(f"{str(path)!r}: sha256 {digest[:16]}... differs from {sha256[:16]}... recorded in "
                            f"{MANIFEST_NAME}: the frame changed after it was rendered (doublespot render on the "
                            "folder redoes it)", path)
    try:
        return read_frame(path, channel=channel)
    except FrameFormatError as error:
        raise BadFrameError(str(error), path) from error


def scene_file_of(folder: str | os.PathLike, frame: str, scenes_dir: str | os.PathLike = "scenes",
                  argument: str = "CAMPAIGN_DIR") -> Path:
    """``scenes_dir/<scene_name>.toml`` of the campaign in ``folder`` (the name from the truth of its
    recorded ``frame``), which must exist.

    Raises
    ------
    simulator.errors.UsageError
        Naming ``--scene`` when that file does not exist (a relative ``scenes_dir`` is resolved against
        the current folder, so a command run outside the repository root needs ``--scene``).
    """
    from simulator.errors import UsageError
    from simulator.io import FrameFormatError
    from simulator.io.exr import read_frame_truth

    try:
        name = read_frame_truth(Path(folder) / frame).scene_name
        if name is None:
            raise FrameFormatError("its truth has no 'scene_name'")
    except FrameFormatError as error:
        raise BadFrameError(f"{argument}: cannot tell which scene {str(Path(folder) / frame)!r} was rendered from "
                            f"({error}); pass --scene", Path(folder) / frame) from error
    path = Path(scenes_dir) / f"{name}.toml"
    if not path.is_file():
        raise UsageError(f"{argument}: the campaign {str(folder)!r} was rendered from scene {name!r}, but "
                         f"{str(path)!r} does not exist (relative to {os.getcwd()!r}); pass --scene PATH to its "
                         "scene file")
    return path
