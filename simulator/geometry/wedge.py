"""The wedge and the receiver's entrance as a Mitsuba 3 scene, and its export to Mitsuba XML.

Mitsuba's PyPI wheels are single precision. The wedge therefore stays axis-aligned (front face exactly
``z = 0``) and the beam is tilted instead; both faces are meshes that carry their exact unit normals as
vertex normals, so ``si.sh_frame.n`` is the float32 rounding of the float64 normal (relative error about
6e-8 on the 36 urad tilt), whereas the geometric normal ``si.n`` of float32 vertices is off by ~3e-4.
The float32 hit points only locate the next segment: directions are carried in float64 by the tracer.
Each face is a single triangle circumscribing its round clear aperture (no edge or vertex under a
beam); the tracer checks the aperture itself as a circle, in float64.

Both faces use Mitsuba's ``dielectric`` with ``int_ior`` the glass and ``ext_ior`` the ambient index,
given explicitly (Mitsuba would silently default the exterior to air, 1.000277). The receiver's entrance
pupil is a disk of the clear aperture with a ``null`` BSDF, facing the wedge at ``receiver.distance_mm``
along the receiver axis. Mitsuba's variant is process-global: :func:`scalar_mitsuba` sets
``scalar_rgb`` for the duration of a block and restores the previous variant.
"""
from __future__ import annotations

import math
import sys
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree

import numpy as np

from ..backend import mitsuba_variant
from ..io.atomic import atomic_write_text, atomic_write_with
from ..scene import Scene
from .frames import receiver_basis
from .index import ambient_index, glass_index

__all__ = ["VARIANT", "WedgeGeometry", "wedge_geometry", "scalar_mitsuba", "build_mitsuba_scene", "write_xml"]

VARIANT = "scalar_rgb"


@dataclass(frozen=True)
class WedgeGeometry:
    """Float64 description of the faces and the entrance pupil (lab frame, mm).

    ``rear_normal`` is the rear face's outward normal ``-(sin a cos psi, sin a sin psi, cos a)``: the glass
    thickens towards azimuth ``psi`` in the face. Each disk is ``(centre, unit normal, radius)``.
    """

    glass_index: float
    ambient_index: float
    front: tuple[np.ndarray, np.ndarray, float]
    rear: tuple[np.ndarray, np.ndarray, float]
    receiver: tuple[np.ndarray, np.ndarray, float]


def wedge_geometry(scene: Scene) -> WedgeGeometry:
    """The faces of ``scene.wedge`` and the receiver's entrance pupil, in float64."""
    w, rx = scene.wedge, scene.receiver
    alpha, psi = w.angle_urad * 1e-6, math.radians(w.tilt_azimuth_deg)
    rear_normal = -np.array([math.sin(alpha) * math.cos(psi), math.sin(alpha) * math.sin(psi), math.cos(alpha)])
    axis = receiver_basis(math.radians(scene.laser.incidence_deg), rx.axis_offset_x_urad * 1e-6,
                          rx.axis_offset_y_urad * 1e-6)[2]
    radius = 0.5 * w.diameter_mm
    return WedgeGeometry(
        glass_index=glass_index(w.glass, scene.laser.wavelength_nm),
        ambient_index=ambient_index(scene.ambient),
        front=(np.zeros(3), np.array([0.0, 0.0, 1.0]), radius),
        rear=(np.array([0.0, 0.0, -w.thickness_mm]), rear_normal, radius),
        receiver=(rx.distance_mm * axis, -axis, 0.5 * rx.aperture_mm),
    )


@contextmanager
def scalar_mitsuba():
    """Yield Mitsuba with the ``scalar_rgb`` variant set; the previous variant is restored afterwards."""
    loaded = sys.modules.get("mitsuba")
    previous = loaded.variant() if loaded is not None else None
    mi = mitsuba_variant(VARIANT)
    try:
        yield mi
    finally:
        if previous is not None and previous != VARIANT:
            mitsuba_variant(previous)


def _face_arrays(centre: np.ndarray, normal: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """One triangle circumscribing the round face: no mesh edge or vertex lies anywhere near a beam.

    A fan of triangles would put an apex under the beam, where float32 ray-triangle tests can miss.
    """
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(helper, normal)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)  # e1 x e2 = normal: the counter-clockwise triangle faces along the normal
    phi = np.radians([90.0, 210.0, 330.0])
    vertices = centre + 2.0 * radius * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    return vertices, np.array([[0, 1, 2]], dtype=np.uint32)


def _mesh(mi, name: str, disk: tuple[np.ndarray, np.ndarray, float], bsdf: dict):
    vertices, faces = _face_arrays(*disk)
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf)
    mesh = mi.Mesh(name, len(vertices), len(faces), props, has_vertex_normals=True)
    params = mi.traverse(mesh)
    params["vertex_positions"] = vertices.astype(np.float32).ravel()
    params["faces"] = faces.ravel()
    params["vertex_normals"] = np.tile(disk[1], (len(vertices), 1)).astype(np.float32).ravel()
    params.update()
    return mesh


def _dielectric(geometry: WedgeGeometry) -> dict:
    return {"type": "dielectric", "int_ior": geometry.glass_index, "ext_ior": geometry.ambient_index}


def build_mitsuba_scene(mi, geometry: WedgeGeometry):
    """The Mitsuba scene of the wedge (shapes ``front``, ``rear``) and the entrance pupil (``receiver``).

    Call inside :func:`scalar_mitsuba` and pass the module it yields.
    """
    return mi.load_dict({
        "type": "scene",
        "front": _mesh(mi, "front", geometry.front, _dielectric(geometry)),
        "rear": _mesh(mi, "rear", geometry.rear, _dielectric(geometry)),
        "receiver": _mesh(mi, "receiver", geometry.receiver, {"type": "null"}),
    })


def write_xml(scene: Scene, path: str | Path) -> Path:
    """Write the wedge scene as Mitsuba XML at ``path``, its meshes as PLY files beside it (each file
    atomically, :mod:`simulator.io.atomic`).

    The file loads with ``mi.load_file`` and renders in Mitsuba's tools: a perspective sensor sits at the
    entrance pupil looking at the wedge, under a constant environment. Load it with ``optimize=False`` to
    trace it (:class:`~simulator.geometry.WedgeTracer` needs the shape ids ``front``, ``rear``,
    ``receiver``; Mitsuba's default optimisation merges meshes that share a BSDF). Returns the XML path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    geometry = wedge_geometry(scene)
    root = ElementTree.Element("scene", version="3.0.0")
    root.append(ElementTree.Comment(
        f" {scene.scene.name}: glass index {geometry.glass_index!r}, ambient index {geometry.ambient_index!r},"
        f" scene hash {scene.scene_hash} "
    ))
    with scalar_mitsuba() as mi:
        for name, disk, bsdf in (("front", geometry.front, _dielectric(geometry)),
                                 ("rear", geometry.rear, _dielectric(geometry)),
                                 ("receiver", geometry.receiver, {"type": "null"})):
            ply = path.with_name(f"{path.stem}-{name}.ply")
            mesh = _mesh(mi, name, disk, bsdf)
            atomic_write_with(ply, lambda tmp, mesh=mesh: mesh.write_ply(str(tmp)))
            shape = ElementTree.SubElement(root, "shape", type="ply", id=name)
            ElementTree.SubElement(shape, "string", name="filename", value=ply.name)
            element = ElementTree.SubElement(shape, "bsdf", type=bsdf["type"])
            for key in ("int_ior", "ext_ior"):
                if key in bsdf:
                    ElementTree.SubElement(element, "float", name=key, value=repr(bsdf[key]))
    centre, normal, _ = geometry.receiver
    sensor = ElementTree.SubElement(root, "sensor", type="perspective")
    ElementTree.SubElement(sensor, "float", name="fov", value="2.0")
    transform = ElementTree.SubElement(sensor, "transform", name="to_world")
    up = "0, 1, 0" if abs(normal[1]) < 0.9 else "1, 0, 0"
    ElementTree.SubElement(transform, "lookat", origin=", ".join(map(repr, centre.tolist())),
                           target="0, 0, 0", up=up)
    film = ElementTree.SubElement(sensor, "film", type="hdrfilm")
    ElementTree.SubElement(film, "integer", name="width", value="256")
    ElementTree.SubElement(film, "integer", name="height", value="256")
    ElementTree.SubElement(root, "emitter", type="constant")
    ElementTree.indent(root)
    atomic_write_text(path, ElementTree.tostring(root, encoding="unicode") + "\n")
    return path
