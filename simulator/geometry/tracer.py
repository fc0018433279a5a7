"""Trace the wedge's reflections with Mitsuba's ``ray_intersect`` and float64 vector optics.

Paths (``order`` = number of rear-face reflections): ``front`` (0: reflection at the front face),
``rear`` (1: refraction in, reflection at the rear face, refraction out) and, when ``[ghosts]`` is
declared, ``ghost{k}`` for ``k = 2 .. max_order`` (``k`` rear and ``k - 1`` internal front reflections).
Mitsuba finds every hit and which face it is; the normal comes from ``si.sh_frame.n``, renormalised in
float64, and the direction, Snell's law, reflection and Fresnel field are carried in float64 (see
:mod:`.wedge` for why this keeps the spacing exact to ~1e-5 px). A path that misses a face or the
entrance pupil is vignetted and left out; the two main spots must arrive.
"""
from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass

import numpy as np

from ..scene import Scene
from .frames import focal_plane_px, receiver_basis, small_rotation, tilted_beam
from .interface import through_interface
from .seidel import local_seidel
from .wedge import WedgeGeometry, build_mitsuba_scene, scalar_mitsuba, wedge_geometry

__all__ = ["Spot", "TraceResult", "WedgeTracer", "trace"]


@dataclass(frozen=True)
class Spot:
    """One traced spot on the detector.

    Attributes
    ----------
    path : str
        ``"front"``, ``"rear"`` or ``"ghost{k}"``.
    order : int
        Number of rear-face reflections.
    x_px, y_px : float
        Paraxial image point in frame pixels (float64), x = column, y = row, pixel centres at integers.
    relative_power : float
        Power reaching the receiver over the incident beam's power (Fresnel, with the polarisation).
    field_height : float
        Distance from the axis point over ``receiver.full_field_mm`` (``h``; 1 at full field).
    field_azimuth_rad : float
        ``atan2(y - cy, x - cx)``: from the detector's ``+x`` towards ``+y``; 0 on the axis.
    seidel_rad : tuple of 5 float
        Local ``(S1 .. S5)`` in radians for the spot model.
    seidel_azimuth_rad : float
        Rotation of the aberration frame to pass to the spot model with ``seidel_rad``.
    direction : tuple of 3 float
        Unit direction of the ray arriving at the receiver, lab frame.
    """

    path: str
    order: int
    x_px: float
    y_px: float
    relative_power: float
    field_height: float
    field_azimuth_rad: float
    seidel_rad: tuple[float, ...]
    seidel_azimuth_rad: float
    direction: tuple[float, float, float]


@dataclass(frozen=True)
class TraceResult:
    """The traced spots (``front``, ``rear``, then ghosts by order) and the indices that were used."""

    spots: tuple[Spot, ...]
    glass_index: float
    ambient_index: float

    def spot(self, path: str) -> Spot:
        """The spot of ``path`` (``"front"``, ``"rear"``, ``"ghost2"``...)."""
        for s in self.spots:
            if s.path == path:
                return s
        raise KeyError(f"no traced spot {path!r}; traced: {[s.path for s in self.spots]}")

    @property
    def spacing_px(self) -> float:
        """Distance between the front and rear spots' paraxial points, in px (float64)."""
        front, rear = self.spot("front"), self.spot("rear")
        return math.hypot(rear.x_px - front.x_px, rear.y_px - front.y_px)

    def to_dict(self) -> dict:
        """Plain-Python form (floats unrounded), as printed by ``doublespot trace --json``."""
        return {
            "glass_index": self.glass_index,
            "ambient_index": self.ambient_index,
            "spacing_px": self.spacing_px,
            "spots": [asdict(s) for s in self.spots],
        }


class _Vignetted(Exception):
    pass


class WedgeTracer:
    """Traces one scene many times (per-frame tilts) on a Mitsuba scene built once.

    Parameters
    ----------
    scene : Scene
        The bench.
    mitsuba_scene : mitsuba.Scene, optional
        A ``scalar_rgb`` scene with shapes ``front``, ``rear``, ``receiver`` (e.g. ``mi.load_file`` of
        :func:`simulator.geometry.write_xml`'s output); built from ``scene`` when omitted.
    """

    def __init__(self, scene: Scene, mitsuba_scene=None):
        self.scene = scene
        self.geometry: WedgeGeometry = wedge_geometry(scene)
        if mitsuba_scene is None:
            with scalar_mitsuba() as mi:
                mitsuba_scene = build_mitsuba_scene(mi, self.geometry)
        self._mitsuba_scene = mitsuba_scene
        g = self.geometry
        self._apertures = {"front": g.front, "rear": g.rear, "receiver": g.receiver}
        det, rx = scene.detector, scene.receiver
        self._pitch_mm = det.pitch_um * 1e-3
        self._focal_px = rx.focal_length_mm / self._pitch_mm
        self._centre = (0.5 * (det.width_px - 1), 0.5 * (det.height_px - 1))
        half_diagonal_mm = 0.5 * self._pitch_mm * math.hypot(det.width_px, det.height_px)
        self._full_field_mm = rx.full_field_mm if rx.full_field_mm is not None else half_diagonal_mm
        max_order = scene.ghosts.max_order if scene.ghosts is not None else 1
        self._paths = [("front", 0), ("rear", 1)] + [(f"ghost{k}", k) for k in range(2, max_order + 1)]

    def __call__(
        self,
        beam_tilt: tuple[float, float] = (0.0, 0.0),
        wedge_tilt: tuple[float, float] = (0.0, 0.0),
        receiver_tilt: tuple[float, float] = (0.0, 0.0),
    ) -> TraceResult:
        """Trace all paths for small tilts in radians, each ``(x, y)`` as in :mod:`.frames`.

        ``beam_tilt`` tilts the incoming beam (jitter, drift), ``wedge_tilt`` the wedge
        (``small_rotation``), ``receiver_tilt`` adds to the receiver axis offsets (bench vibration).
        """
        theta = math.radians(self.scene.laser.incidence_deg)
        rx = self.scene.receiver
        basis = receiver_basis(theta, rx.axis_offset_x_urad * 1e-6 + receiver_tilt[0],
                               rx.axis_offset_y_urad * 1e-6 + receiver_tilt[1])
        rotation = small_rotation(theta, *wedge_tilt)
        # The wedge stays axis-aligned: a wedge tilt R is applied as R^T to the beam and the receiver.
        d_in = rotation.T @ tilted_beam(theta, *beam_tilt)
        basis_wedge = basis @ rotation
        fields = self._input_fields(d_in)
        spots = []
        with scalar_mitsuba() as mi:
            for path, order in self._paths:
                try:
                    outs = [self._trace_path(mi, d_in, e, order) for e in fields]
                except _Vignetted:
                    if order <= 1:
                        raise ValueError(
                            f"the {path} reflection misses the wedge or the receiver aperture; check "
                            "wedge.diameter_mm, receiver.aperture_mm, receiver.distance_mm and the axis offsets"
                        ) from None
                    continue
                direction = outs[0][0]
                power = float(np.mean([np.vdot(e, e).real for _, e in outs]))
                spots.append(self._spot(path, order, direction, basis_wedge, rotation, power))
        if self.scene.ghosts is not None:
            floor = self.scene.ghosts.min_relative_power
            spots = [s for s in spots if s.order <= 1 or s.relative_power >= floor]
        g = self.geometry
        return TraceResult(spots=tuple(spots), glass_index=g.glass_index, ambient_index=g.ambient_index)

    def _input_fields(self, d: np.ndarray) -> list[np.ndarray]:
        s = np.array([0.0, 1.0, 0.0]) - d[1] * d
        s /= np.linalg.norm(s)
        p = np.cross(s, d)
        pol = self.scene.laser.polarisation
        if pol.type == "unpolarised":
            return [s.astype(complex), p.astype(complex)]
        a = math.radians(pol.angle_deg)
        return [(math.cos(a) * s + math.sin(a) * p).astype(complex)]

    def _hit(self, mi, origin, d: np.ndarray, expected: str):
        ray = mi.Ray3f(origin, mi.Vector3f(*d)) if not hasattr(origin, "spawn_ray") else origin.spawn_ray(
            mi.Vector3f(*d))
        si = self._mitsuba_scene.ray_intersect(ray)
        if not si.is_valid() or si.shape.id() != expected:
            raise _Vignetted(expected)
        centre, normal, radius = self._apertures[expected]
        offset = np.array(si.p, dtype=np.float64) - centre
        if np.linalg.norm(offset - np.dot(offset, normal) * normal) > radius:
            raise _Vignetted(expected)
        n = np.array(si.sh_frame.n, dtype=np.float64)
        return si, n / np.linalg.norm(n)

    def _trace_path(self, mi, d: np.ndarray, field: np.ndarray, order: int):
        n_g, n_0 = self.geometry.glass_index, self.geometry.ambient_index
        start = mi.Point3f(*(-0.5 * self.scene.receiver.distance_mm * d))
        si, n = self._hit(mi, start, d, "front")
        if order == 0:
            field, d = through_interface(field, d, n, n_0, n_g, transmit=False)
        else:
            field, d = through_interface(field, d, n, n_0, n_g, transmit=True)
            for k in range(1, order + 1):
                si, n = self._hit(mi, si, d, "rear")
                field, d = through_interface(field, d, n, n_g, n_0, transmit=False)
                si, n = self._hit(mi, si, d, "front")
                field, d = through_interface(field, d, n, n_g, n_0, transmit=k == order)
        self._hit(mi, si, d, "receiver")
        return d, field

    def _spot(self, path, order, d_wedge, basis_wedge, rotation, power) -> Spot:
        x, y = focal_plane_px(d_wedge, basis_wedge, self._focal_px, self._centre)
        cx, cy = self._centre
        distortion = self.scene.receiver.distortion
        if distortion is not None:
            r2 = ((x - cx) ** 2 + (y - cy) ** 2) * self._pitch_mm**2
            scale = 1.0 + distortion.k1_per_mm2 * r2 + distortion.k2_per_mm4 * r2 * r2
            x, y = cx + (x - cx) * scale, cy + (y - cy) * scale
        h = math.hypot(x - cx, y - cy) * self._pitch_mm / self._full_field_mm
        azimuth = math.atan2(y - cy, x - cx) if h > 0.0 else 0.0
        seidel, seidel_azimuth = local_seidel(self.scene.aberrations, path, h, azimuth)
        return Spot(path=path, order=order, x_px=float(x), y_px=float(y), relative_power=power,
                    field_height=h, field_azimuth_rad=azimuth, seidel_rad=tuple(float(v) for v in seidel),
                    seidel_azimuth_rad=seidel_azimuth, direction=tuple(float(v) for v in rotation @ d_wedge))


@functools.lru_cache(maxsize=16)
def _tracer(scene: Scene) -> WedgeTracer:
    return WedgeTracer(scene)


def trace(
    scene: Scene,
    beam_tilt: tuple[float, float] = (0.0, 0.0),
    wedge_tilt: tuple[float, float] = (0.0, 0.0),
    receiver_tilt: tuple[float, float] = (0.0, 0.0),
) -> TraceResult:
    """Trace ``scene`` (front, rear and declared ghosts) for small tilts in radians; see :class:`WedgeTracer`.

    The Mitsuba scene is built once per scene and reused, so per-frame calls with a jitter tilt are cheap.
    """
    return _tracer(scene)(beam_tilt=beam_tilt, wedge_tilt=wedge_tilt, receiver_tilt=receiver_tilt)
