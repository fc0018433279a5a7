"""Frame files: lossless OpenEXR images that carry their own truth, written atomically.

``write_frame(path, image, truth)`` stores a float32 frame and its truth (see :mod:`simulator.io.truth`
for the schema) and seals it with a checksum of its content; ``read_frame(path)`` returns
``(image, truth)`` after checking that seal.
"""
from simulator.io.atomic import atomic_write_bytes, remove_partials
from simulator.io.exr import (
    CHECKSUM_ATTRIBUTE,
    LOSSLESS_COMPRESSIONS,
    TRUTH_ATTRIBUTE,
    FrameFormatError,
    compression_name,
    content_checksum,
    encode_frame,
    frame_checksum,
    read_frame,
    read_truth,
    write_frame,
)
from simulator.io.truth import normalise_truth, software_version

__all__ = [
    "CHECKSUM_ATTRIBUTE",
    "LOSSLESS_COMPRESSIONS",
    "TRUTH_ATTRIBUTE",
    "FrameFormatError",
    "atomic_write_bytes",
    "compression_name",
    "content_checksum",
    "encode_frame",
    "frame_checksum",
    "normalise_truth",
    "read_frame",
    "read_truth",
    "remove_partials",
    "software_version",
    "write_frame",
]
