"""Geometry of the wedge bench: Mitsuba 3 scene, float64 tracing, Fresnel powers, focal-plane mapping.

``trace(scene, beam_tilt=(0, 0)) -> TraceResult`` gives each spot's paraxial position (frame px, float64),
relative power, field height and azimuth, and local Seidel vector. See ``docs/bench.md``.
"""
from .index import ambient_index, glass_index, sellmeier_index
from .interface import fresnel_coefficients, fresnel_powers, reflect, refract, through_interface
from .tracer import Spot, TraceResult, WedgeTracer, trace
from .wedge import WedgeGeometry, build_mitsuba_scene, scalar_mitsuba, wedge_geometry, write_xml

__all__ = [
    "trace", "TraceResult", "Spot", "WedgeTracer", "glass_index", "ambient_index", "sellmeier_index",
    "fresnel_coefficients", "fresnel_powers", "reflect", "refract", "through_interface", "WedgeGeometry",
    "wedge_geometry", "build_mitsuba_scene", "scalar_mitsuba", "write_xml",
]
