"""Full-frame rendering of the wedge bench into frames that carry their own truth (``docs/rendering.md``).

``FrameRenderer(scene)(i) -> (image, truth)`` renders frame ``i``: per-frame pointing, the Mitsuba trace,
one batched wave-optics call for the spot windows, placement at sub-pixel accuracy into the frame, then
only the declared detector stages. ``doublespot render`` runs it as a campaign; ``doublespot preview``
draws a PNG of a frame.

Names are imported on first use, so ``doublespot --help`` (which imports :mod:`.cli`) stays fast.
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "FrameRenderer": "frame", "SpotWindows": "frame", "STREAMS": "frame",
    "FrameTilts": "pointing", "draw_tilts": "pointing",
    "window_origins": "placement", "place_windows": "placement",
    "apply_detector": "detector", "frame_shot_noise": "shot", "flat_poisson": "shot",
    "frame_truth": "truth",
    "FrameTooLargeError": "memory", "check_frame_memory": "memory",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
