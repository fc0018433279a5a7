"""Whether a frame fits in memory, checked before any frame-sized array is allocated.

A frame's peak is about :data:`BYTES_PER_PIXEL` bytes per detector pixel in each rendering process: the
float64 expected frame, the lit mask, the shot-noise words and counts, the read-noise draw, the float32
image and its EXR encoding (41 bytes per pixel measured with ``tracemalloc`` on both paper scenes, plus
the image held while it is encoded). A 2048 x 2048 frame needs ~200 MB; the 65536 x 65536 frame that
the scene schema allows would need ~192 GiB and is refused up front, naming both numbers.
"""
from __future__ import annotations

from pathlib import Path

from ..errors import UsageError

__all__ = ["BYTES_PER_PIXEL", "FrameTooLargeError", "available_memory_bytes", "frame_memory_bytes",
           "check_frame_memory"]

#: Peak bytes per detector pixel while one process renders and encodes a frame (module notes).
BYTES_PER_PIXEL = 48
_GIB = float(1 << 30)


class FrameTooLargeError(UsageError):
    """A frame needs more memory than the machine has available."""


def frame_memory_bytes(height_px: int, width_px: int) -> int:
    """Peak bytes one process needs to render and encode a ``height_px x width_px`` frame."""
    return int(height_px) * int(width_px) * BYTES_PER_PIXEL


def available_memory_bytes(meminfo: str | Path = "/proc/meminfo") -> int | None:
    """``MemAvailable`` of ``/proc/meminfo`` in bytes; ``None`` where it cannot be read (not Linux)."""
    try:
        for line in Path(meminfo).read_text().splitlines():
            if line.startswith("MemAvailable:"):
                value, unit = line.split()[1:3]
                return int(value) * {"kB": 1 << 10, "mB": 1 << 20, "gB": 1 << 30}.get(unit, 1)
    except (OSError, ValueError, IndexError):
        return None
    return None


def check_frame_memory(height_px: int, width_px: int, processes: int = 1,
                       available: int | None = None) -> None:
    """Raise :class:`FrameTooLargeError` if ``processes`` frames of this size at once exceed the memory
    available (``available`` bytes, default :func:`available_memory_bytes`; no check where unknown)."""
    available = available_memory_bytes() if available is None else available
    if available is None:
        return
    each = frame_memory_bytes(height_px, width_px)
    need = each * max(1, int(processes))
    if need > available:
        times = f" x {processes} rendering processes = {need / _GIB:.1f} GiB" if processes > 1 else ""
        raise FrameTooLargeError(
            f"a {width_px} x {height_px} px frame needs about {each / _GIB:.1f} GiB of memory per rendering "
            f"process ({BYTES_PER_PIXEL} bytes per pixel){times}, but {available / _GIB:.1f} GiB is available "
            "(MemAvailable, /proc/meminfo); use a smaller detector (detector.width_px, detector.height_px)"
            + (" or fewer workers" if processes > 1 else ""))
