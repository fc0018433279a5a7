"""Geometry of the wedge bench: Mitsuba 3 scene, float64 tracing, Fresnel powers, focal-plane mapping.

``trace(scene, beam_tilt=(0, 0)) -> TraceResult`` gives each spot's paraxial position (frame px, float64),
relative power, field height and azimuth, and local Seidel vector. See ``docs/bench.md``.

Names are imported on first use, so ``doublespot --help`` (which imports :mod:`.cli`) stays fast.
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "trace": "tracer", "TraceResult": "tracer", "Spot": "tracer", "WedgeTracer": "tracer",
    "glass_index": "index", "ambient_index": "index", "sellmeier_index": "index",
    "fresnel_coefficients": "interface", "fresnel_powers": "interface", "reflect": "interface",
    "refract": "interface", "through_interface": "interface",
    "WedgeGeometry": "wedge", "wedge_geometry": "wedge", "build_mitsuba_scene": "wedge",
    "scalar_mitsuba": "wedge", "write_xml": "wedge",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
