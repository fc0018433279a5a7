"""The truth of a rendered frame, in the schema of :mod:`simulator.io.truth` plus the renderer's fields.

Per spot (``spots[k]``, in the trace's order: ``front``, ``rear``, then ghosts by order):

- ``path``: ``"front"``, ``"rear"``, ``"ghost{k}"``;
- ``position_px``: paraxial image point ``[x, y]`` in frame px, float64 (x = column, y = row, pixel
  centres at integers): where the spot's centre lies with every aberration at zero;
- ``seidel_rad``: local ``[S1 .. S5]`` in radians; ``seidel_azimuth_rad``: rotation of the aberration
  frame (``t = 0`` along it) that the spot model used;
- ``power``: photo-electrons of the whole spot, ``relative_power * laser.signal_e``;
  ``relative_power``: over the incident beam (Fresnel);
- ``field_height``, ``window_origin_px`` (``[x0, y0]`` of the window's pixel ``[0, 0]``),
  ``energy_in_window`` (fraction of the spot's light inside its window, before clipping at the detector).

Frame fields: ``spacing_px`` (true distance of the front and rear paraxial points, float64),
``beam_tilt_rad``, ``wedge_tilt_rad``, ``receiver_tilt_rad`` (``[x, y]`` drawn for this frame),
``time_s``, ``unit`` of the pixels, ``scene_name``, ``glass_index``, ``ambient_index``, ``window_px``,
and ``scene_hash``, ``seed``, ``frame_index``, ``software_version``.
"""
from __future__ import annotations

from typing import Any

from ..geometry import TraceResult
from ..io import software_version
from ..scene import Scene

__all__ = ["frame_truth"]


def frame_truth(scene: Scene, index: int, tilts, traced: TraceResult, windows, unit: str) -> dict[str, Any]:
    """The truth dict of frame ``index`` (see the module notes); plain Python floats, unrounded."""
    energy = windows.intensity.sum(axis=(1, 2))
    spots = []
    for k, s in enumerate(traced.spots):
        spots.append({
            "path": s.path,
            "position_px": [float(s.x_px), float(s.y_px)],
            "seidel_rad": [float(v) for v in s.seidel_rad],
            "seidel_azimuth_rad": float(s.seidel_azimuth_rad),
            "power": float(windows.power_e[k]),
            "relative_power": float(s.relative_power),
            "field_height": float(s.field_height),
            "window_origin_px": [int(v) for v in windows.origins[k]],
            "energy_in_window": float(energy[k]),
        })
    return {
        "scene_hash": scene.scene_hash,
        "seed": scene.sequence.seed,
        "frame_index": int(index),
        "software_version": software_version(),
        "scene_name": scene.scene.name,
        "time_s": int(index) / scene.detector.frame_rate_hz,
        "unit": unit,
        "window_px": int(windows.intensity.shape[-1]),
        "glass_index": float(traced.glass_index),
        "ambient_index": float(traced.ambient_index),
        "spacing_px": float(traced.spacing_px),
        "beam_tilt_rad": [float(v) for v in tilts.beam_tilt_rad],
        "wedge_tilt_rad": [float(v) for v in tilts.wedge_tilt_rad],
        "receiver_tilt_rad": [float(v) for v in tilts.receiver_tilt_rad],
        "spots": spots,
    }
