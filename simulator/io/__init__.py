"""Frame files: lossless OpenEXR images that carry their own truth, written atomically.

``write_frame(path, image, truth)`` stores a float32 frame and its truth (see :mod:`simulator.io.truth`
for the schema); ``read_frame(path)`` returns ``(image, truth)``.
"""
from simulator.io.atomic import atomic_write_bytes, remove_partials
from simulator.io.exr import (
    LOSSLESS_COMPRESSIONS,
    TRUTH_ATTRIBUTE,
    FrameFormatError,
    compression_name,
    encode_frame,
    read_frame,
    read_truth,
    write_frame,
)
from simulator.io.truth import normalise_truth, software_version

__all__ = [
    "LOSSLESS_COMPRESSIONS",
    "TRUTH_ATTRIBUTE",
    "FrameFormatError",
    "atomic_write_bytes",
    "compression_name",
    "encode_frame",
    "normalise_truth",
    "read_frame",
    "read_truth",
    "remove_partials",
    "software_version",
    "write_frame",
]
