"""OpenEXR frames: one lossless float32 channel plus the frame's truth as JSON in the header.

A frame file is a single-part scanline OpenEXR image with one FLOAT channel (default ``"Y"``, which
other readers such as Mitsuba's ``Bitmap`` take as a luminance image) indexed ``[row, col]``, and a
string attribute :data:`TRUTH_ATTRIBUTE` holding the truth JSON of :mod:`simulator.io.truth`, and a
string attribute :data:`CHECKSUM_ATTRIBUTE` that seals the content: ``"crc32:XXXXXXXX"``, the CRC-32 of
the channel name, the image shape, that truth JSON and the float32 pixels (:func:`content_checksum`).
:func:`read_frame` recomputes it, so a frame whose pixels or truth changed after writing is refused even
when it still decodes, and a campaign adopts an unrecorded frame only when its seal holds.  CRC-32 (7 ms
on a 2048 x 2048 frame, against 56 ms for SHA-256) catches every burst of up to 32 flipped bits and
misses other accidental damage once in 4e9; it guards against accidents, not forgery.  Frames written
before the seal existed have no such attribute and read as before.

Only lossless compressions are accepted.  DWAA/DWAB are lossy (they were seen to change noisy pixels
by 30 to 46 DN), PXR24 rounds float32 to 24 bits, and B44/B44A are lossy for half data; all are
refused.  Pixels are stored as float32: photo-electron counts and DN values up to 2**24 are exact
integers in float32, and the estimators work in float32 windows anyway; positions never go through
pixels, they are in the truth as float64.
"""
from __future__ import annotations

import hashlib
import io
import os
import zlib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import OpenEXR

from simulator.errors import InputError
from simulator.io.atomic import atomic_write_bytes
from simulator.io.frame_truth import FrameTruth
from simulator.io.truth import truth_from_json, truth_to_json

__all__ = [
    "TRUTH_ATTRIBUTE",
    "CHECKSUM_ATTRIBUTE",
    "LOSSLESS_COMPRESSIONS",
    "FrameFormatError",
    "compression_name",
    "encode_frame",
    "write_frame",
    "read_frame",
    "read_truth",
    "read_frame_truth",
    "typed_truth",
    "content_checksum",
    "frame_checksum",
]

TRUTH_ATTRIBUTE = "doublespot_truth"
CHECKSUM_ATTRIBUTE = "doublespot_checksum"
_CHECKSUM_TAG = b"doublespot-frame-content\0"
LOSSLESS_COMPRESSIONS: dict[str, OpenEXR.Compression] = {
    "ZIP": OpenEXR.ZIP_COMPRESSION,
    "PIZ": OpenEXR.PIZ_COMPRESSION,
    "ZIPS": OpenEXR.ZIPS_COMPRESSION,
    "RLE": OpenEXR.RLE_COMPRESSION,
    "NONE": OpenEXR.NO_COMPRESSION,
}
_LOSSY = ("DWAA", "DWAB", "PXR24", "B44", "B44A")


class FrameFormatError(InputError):
    """A file is not a readable frame: not OpenEXR, truncated, or without the expected channel/truth."""


def compression_name(compression: str | OpenEXR.Compression) -> str:
    """Canonical name (a key of :data:`LOSSLESS_COMPRESSIONS`) of a lossless compression.

    Accepts a name in any case, with or without ``_COMPRESSION``, or an ``OpenEXR.Compression``.

    Raises
    ------
    ValueError
        For a lossy compression (DWAA, DWAB, PXR24, B44, B44A) or an unknown one, listing the allowed.
    """
    name = compression.name if isinstance(compression, OpenEXR.Compression) else str(compression)
    key = name.upper().removesuffix("_COMPRESSION")
    if key == "NO":
        key = "NONE"
    if key in LOSSLESS_COMPRESSIONS:
        return key
    allowed = ", ".join(LOSSLESS_COMPRESSIONS)
    if key in _LOSSY:
        raise ValueError(f"compression={compression!r} is lossy and would change pixel values; "
                         f"allowed (lossless): {allowed}")
    raise ValueError(f"compression={compression!r} is not supported; allowed (lossless): {allowed}")


def _image(image: Any) -> np.ndarray:
    array = np.asarray(image)
    if array.ndim != 2 or 0 in array.shape:
        raise ValueError(f"image must be a non-empty 2-D array [row, col], got shape {array.shape}")
    if not (np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)):
        raise ValueError(f"image dtype={array.dtype} must be a real number type")
    with np.errstate(over="ignore"):
        array = np.ascontiguousarray(array, dtype=np.float32)
    if not np.isfinite(array).all():
        bad = np.argwhere(~np.isfinite(array))[0]
        raise ValueError(f"image has a non-finite pixel {array[tuple(bad)]!r} at [row, col]="
                         f"{bad.tolist()} (as float32); frames hold finite values only")
    return array


def content_checksum(pixels: np.ndarray, truth_json: str, channel: str) -> str:
    """The seal :func:`encode_frame` stores in :data:`CHECKSUM_ATTRIBUTE`: ``"crc32:XXXXXXXX"``.

    CRC-32 over a fixed tag, the channel name, the shape ``"ROWSxCOLS"``, the truth JSON text exactly
    as stored, and the pixels as little-endian float32 in C order.
    """
    array = np.ascontiguousarray(pixels, dtype="<f4")
    crc = zlib.crc32(_CHECKSUM_TAG)
    crc = zlib.crc32(f"{channel}\0{array.shape[0]}x{array.shape[1]}\0".encode(), crc)
    crc = zlib.crc32(truth_json.encode() + b"\0", crc)
    crc = zlib.crc32(array, crc)
    return f"crc32:{crc:08x}"


def encode_frame(image: Any, truth: Mapping[str, Any], channel: str = "Y",
                 compression: str | OpenEXR.Compression = "ZIP") -> bytes:
    """Encode a frame as the bytes of an OpenEXR file (see :func:`write_frame` for the parameters)."""
    if not isinstance(channel, str) or not channel:
        raise ValueError(f"channel={channel!r} must be a non-empty str")
    text = truth_to_json(truth)
    pixels = _image(image)
    header = {
        "compression": LOSSLESS_COMPRESSIONS[compression_name(compression)],
        "type": OpenEXR.scanlineimage,
        TRUTH_ATTRIBUTE: text,
        CHECKSUM_ATTRIBUTE: content_checksum(pixels, text, channel),
    }
    buffer = io.BytesIO()
    OpenEXR.File(header, {channel: pixels}).write(buffer)
    return buffer.getvalue()


def write_frame(path: str | os.PathLike, image: Any, truth: Mapping[str, Any], channel: str = "Y",
                compression: str | OpenEXR.Compression = "ZIP",
                before_replace: Callable[[Path], None] | None = None) -> str:
    """Write a frame to ``path`` atomically and return the SHA-256 (hex) of the bytes written.

    Parameters
    ----------
    path
        Destination file; its folder must exist.  The file appears complete or not at all (temporary
        file in the same folder, fsync, :func:`os.replace`).
    image
        Frame as a 2-D array ``[row, col]`` (x = column, y = row).  Stored as float32: values that
        float32 cannot hold exactly (integers above 2**24, most non-integers) are rounded to float32;
        non-finite values are refused.
    truth
        The frame's truth (schema in :mod:`simulator.io.truth`); ``software_version`` is added when
        absent.  Stored as exact JSON in the header attribute :data:`TRUTH_ATTRIBUTE`.
    channel
        Name of the single pixel channel (default ``"Y"``, luminance for other EXR readers).
    compression
        A lossless OpenEXR compression, by name (``"ZIP"``, ``"PIZ"``, ``"ZIPS"``, ``"RLE"``,
        ``"NONE"``) or as ``OpenEXR.Compression``.
    before_replace
        Passed to :func:`simulator.io.atomic_write_bytes`: called with the temporary file just before
        it is renamed into place; raising there leaves ``path`` untouched.

    Raises
    ------
    ValueError
        For a lossy or unknown compression, an image that is not 2-D, real and finite, an empty
        channel name, or invalid truth.
    """
    data = encode_frame(image, truth, channel=channel, compression=compression)
    atomic_write_bytes(path, data, before_replace=before_replace)
    return hashlib.sha256(data).hexdigest()


def _open(path: str | os.PathLike, header_only: bool) -> OpenEXR.File:
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no frame file at {os.fspath(path)!r}")
    try:
        return OpenEXR.File(os.fspath(path), separate_channels=True, header_only=header_only)
    except (RuntimeError, ValueError) as exc:
        raise FrameFormatError(f"{os.fspath(path)!r} is not a readable OpenEXR file: {exc}") from exc


def _truth_text(exr: OpenEXR.File, path: str | os.PathLike) -> str:
    try:
        header = exr.header()
    except (ValueError, RuntimeError) as exc:
        # OpenEXR opens a file whose pixel data ends early, but then holds no readable part.
        raise FrameFormatError(f"{os.fspath(path)!r} is truncated or corrupt: OpenEXR cannot read its "
                               f"header and pixel data ({exc})") from exc
    try:
        text = header[TRUTH_ATTRIBUTE]
    except KeyError as exc:
        raise FrameFormatError(f"{os.fspath(path)!r} has no {TRUTH_ATTRIBUTE!r} header attribute; "
                               "it was not written by write_frame") from exc
    if not isinstance(text, str):
        raise FrameFormatError(f"{os.fspath(path)!r}: header {TRUTH_ATTRIBUTE!r} is not a string")
    return text


def _truth(exr: OpenEXR.File, path: str | os.PathLike, text: str | None = None) -> dict[str, Any]:
    if text is None:
        text = _truth_text(exr, path)
    try:
        return truth_from_json(text)
    except ValueError as exc:
        raise FrameFormatError(f"{os.fspath(path)!r}: header {TRUTH_ATTRIBUTE!r} is not valid truth "
                               f"JSON: {exc}") from exc


def read_truth(path: str | os.PathLike) -> dict[str, Any]:
    """Read only the truth of the frame at ``path`` (the header; pixels are not decoded).

    Raises
    ------
    FileNotFoundError
        If there is no file at ``path``.
    FrameFormatError
        If the file is not OpenEXR or carries no truth.
    """
    return _truth(_open(path, header_only=True), path)


def read_frame_truth(path: str | os.PathLike) -> FrameTruth:
    """The typed truth of the frame at ``path`` (:class:`~simulator.io.frame_truth.FrameTruth`; the header
    only, pixels are not decoded). Its values are those :func:`read_truth` returns, bit for bit.

    Raises
    ------
    FileNotFoundError
        If there is no file at ``path``.
    FrameFormatError
        If the file is not OpenEXR, carries no truth, or a truth field is malformed (named).
    """
    return typed_truth(read_truth(path), path)


def typed_truth(truth: Mapping[str, Any] | FrameTruth, path: str | os.PathLike) -> FrameTruth:
    """``truth`` (a dict :func:`read_frame` returned for ``path``) as a checked :class:`FrameTruth`.

    Raises
    ------
    FrameFormatError
        Naming the file and the field when a truth field is malformed.
    """
    try:
        return FrameTruth.from_dict(truth, f"{os.fspath(path)!r}: header {TRUTH_ATTRIBUTE!r}")
    except InputError as exc:
        raise FrameFormatError(str(exc)) from None


def frame_checksum(path: str | os.PathLike) -> str | None:
    """The seal stored in the frame at ``path`` (:data:`CHECKSUM_ATTRIBUTE`), ``None`` if it has none.

    Only the header is read.  Raises like :func:`read_truth`.
    """
    exr = _open(path, header_only=True)
    _truth_text(exr, path)
    value = exr.header().get(CHECKSUM_ATTRIBUTE)
    return value if isinstance(value, str) else None


def read_frame(path: str | os.PathLike, channel: str | None = None, verify: bool = True,
               ) -> tuple[np.ndarray, dict[str, Any]]:
    """Read a frame written by :func:`write_frame`.

    Parameters
    ----------
    path
        The ``.exr`` file.
    channel
        Channel to return; ``None`` takes the file's only channel.
    verify
        Recompute the frame's seal (:data:`CHECKSUM_ATTRIBUTE`) when it has one and refuse the frame if
        it does not match (the default); frames without a seal are read unchecked.

    Returns
    -------
    image : numpy.ndarray
        float32 array ``[row, col]``, bit for bit the pixels that were written.
    truth : dict
        The truth JSON as Python objects (vectors come back as lists; floats exactly as written).

    Raises
    ------
    FileNotFoundError
        If there is no file at ``path``.
    FrameFormatError
        If the file is not a complete OpenEXR image, lacks the channel or the truth, its channel is
        not floating point, or (with ``verify``) its pixels or truth do not match its seal.
    """
    exr = _open(path, header_only=False)
    text = _truth_text(exr, path)
    truth = _truth(exr, path, text)
    try:
        channels = exr.channels()
    except (RuntimeError, ValueError) as exc:
        raise FrameFormatError(f"{os.fspath(path)!r}: pixel data cannot be read: {exc}") from exc
    if channel is None:
        if len(channels) != 1:
            raise FrameFormatError(f"{os.fspath(path)!r} has channels {sorted(channels)}; pass channel=")
        channel = next(iter(channels))
    if channel not in channels:
        raise FrameFormatError(f"{os.fspath(path)!r} has no channel {channel!r}; it has {sorted(channels)}")
    pixels = channels[channel].pixels
    if pixels is None or pixels.ndim != 2 or not np.issubdtype(pixels.dtype, np.floating):
        raise FrameFormatError(f"{os.fspath(path)!r}: channel {channel!r} is not a 2-D floating-point "
                               "image")
    image = np.ascontiguousarray(pixels, dtype=np.float32)
    stored = exr.header().get(CHECKSUM_ATTRIBUTE) if verify else None
    if stored is not None:
        actual = content_checksum(image, text, channel)
        if stored != actual:
            raise FrameFormatError(f"{os.fspath(path)!r}: its content does not match its seal "
                                   f"({CHECKSUM_ATTRIBUTE} {stored!r}, computed {actual!r}); the pixels "
                                   "or the truth changed after it was written")
    return image, truth
