"""A frame's truth as a typed record: :class:`FrameTruth` with its :class:`SpotTruth` entries.

The fields of :mod:`simulator.io.truth` (and the renderer's, :mod:`simulator.render.truth`) that readers
use are typed and checked; every other field is kept as written. No value is converted: a float read
from the header keeps its bits, an int stays an int, so :meth:`FrameTruth.to_dict` is the truth dict
:func:`simulator.io.read_frame` returns. :func:`simulator.io.exr.read_frame_truth` reads one from a
frame file's header.
"""
from __future__ import annotations

import math
from typing import Any, ClassVar

from simulator.errors import InputError
from simulator.records import Record, checked

__all__ = ["SpotTruth", "FrameTruth"]


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _vector(length: int) -> Any:
    return checked(list[int | float], lambda v: isinstance(v, list) and len(v) == length and all(map(_is_number, v)),
                   f"must be {length} finite numbers")


Number = checked(int | float, _is_number, "must be a finite number")
Count = checked(int, lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0, "must be an integer >= 0")
Text = checked(str, lambda v: isinstance(v, str) and bool(v), "must be a non-empty string")
Pixel = checked(list[int], lambda v: isinstance(v, list) and len(v) == 2
                and all(isinstance(k, int) and not isinstance(k, bool) for k in v), "must be 2 integers [x, y]")


class SpotTruth(Record):
    """One spot of a frame: its path label, paraxial position (frame px, ``[x, y]``), Seidel vector (rad)
    and power; the renderer adds the aberration azimuth, its window's origin and energy."""

    path: Text
    position_px: _vector(2)
    seidel_rad: _vector(5)
    power: checked(int | float, lambda v: _is_number(v) and v >= 0, "must be a number >= 0")
    seidel_azimuth_rad: Number | None = None
    window_origin_px: Pixel | None = None
    energy_in_window: Number | None = None


class FrameTruth(Record):
    """The truth a frame carries (schema in :mod:`simulator.io.truth` and :mod:`simulator.render.truth`)."""

    KIND: ClassVar[str] = "a frame truth"

    scene_hash: Text
    seed: Count
    frame_index: Count
    software_version: Text
    spots: list[SpotTruth]
    scene_name: Text | None = None
    unit: str | None = None
    window_px: Count | None = None

    @classmethod
    def from_dict(cls, data: Any, source: str = "truth") -> FrameTruth:
        """Validate a truth dict; raises :class:`InputError` ``SOURCE: field = value: reason``."""
        return cls.parse(data, source)

    def spot(self, path: str) -> SpotTruth:
        """The spot of ``path`` (``"front"``, ``"rear"``, ``"ghost2"`` ...); raises naming the frame."""
        for spot in self.spots:
            if spot.path == path:
                return spot
        raise InputError(f"truth of frame {self.frame_index}: no spot {path!r} (it has "
                         f"{', '.join(s.path for s in self.spots) or 'none'})")

    def pair(self, paths: tuple[str, str] = ("front", "rear")) -> tuple[SpotTruth, SpotTruth]:
        """The spots of ``paths``, in that order."""
        return self.spot(paths[0]), self.spot(paths[1])
