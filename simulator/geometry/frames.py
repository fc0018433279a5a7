"""Float64 frames of the bench: the incoming beam, the receiver axis, wedge tilts, and the focal plane.

Lab frame (mm): front face ``z = 0``, outward normal ``+z``, plane of incidence ``x-z``. For an incidence
``theta`` the nominal beam travels along ``d0 = (-sin theta, 0, -cos theta)`` and its front reflection
along ``r0 = (-sin theta, 0, cos theta)``. The nominal reflection frame is ``(u0, v0, r0)`` with
``v0 = +y`` and ``u0 = v0 x r0 = (cos theta, 0, sin theta)``.

The receiver axis ``a = normalize(r0 + tan(ox) u0 + tan(oy) v0)`` (``ox, oy`` the axis offsets), with
``u`` the part of ``u0`` perpendicular to ``a`` and ``v = a x u``. A ray arriving along ``r`` focuses at::

    x = cx + (f / pitch) (r.u) / (r.a),     y = cy + (f / pitch) (r.v) / (r.a)

(``f tan`` of the field angle), with ``(cx, cy) = ((width - 1) / 2, (height - 1) / 2)``: the receiver axis
hits the detector's centre, ``(1023.5, 1023.5)`` on a 2048 x 2048 array. Detector ``+x`` (columns) is the
image of ``u``, ``+y`` (rows) that of ``v``; a real telescope's image inversion is folded into this choice.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["nominal_frame", "tilted_beam", "receiver_basis", "small_rotation", "focal_plane_px"]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def nominal_frame(incidence_rad: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(d0, u0, v0, r0)`` for incidence ``incidence_rad`` (see the module notes)."""
    s, c = math.sin(incidence_rad), math.cos(incidence_rad)
    return (np.array([-s, 0.0, -c]), np.array([c, 0.0, s]), np.array([0.0, 1.0, 0.0]), np.array([-s, 0.0, c]))


def tilted_beam(incidence_rad: float, tilt_x_rad: float, tilt_y_rad: float) -> np.ndarray:
    """Incoming direction tilted so that its front reflection is ``normalize(r0 + tan(tx) u0 + tan(ty) v0)``.

    A positive ``tilt_x_rad`` (``tilt_y_rad``) thus moves every spot towards the detector's ``+x`` (``+y``)
    by about ``f tilt / pitch`` px. The tilt is applied as its mirror image at the front face ``z = 0``.
    """
    d0, u0, v0, _ = nominal_frame(incidence_rad)
    mirror = np.array([1.0, 1.0, -1.0])
    return _unit(d0 + math.tan(tilt_x_rad) * u0 * mirror + math.tan(tilt_y_rad) * v0 * mirror)


def receiver_basis(incidence_rad: float, offset_x_rad: float, offset_y_rad: float) -> np.ndarray:
    """Rows ``(u, v, a)`` of the receiver frame as a (3, 3) float64 array (see the module notes)."""
    _, u0, v0, r0 = nominal_frame(incidence_rad)
    a = _unit(r0 + math.tan(offset_x_rad) * u0 + math.tan(offset_y_rad) * v0)
    u = _unit(u0 - np.dot(u0, a) * a)
    return np.stack([u, np.cross(a, u), a])


def small_rotation(incidence_rad: float, tilt_x_rad: float, tilt_y_rad: float) -> np.ndarray:
    """Rotation matrix of a wedge tilt: about ``v0`` by ``tilt_x`` and about ``-u0`` by ``tilt_y`` (Rodrigues).

    At normal incidence it turns the front normal towards ``+x`` (``+y``) so that the front reflection
    turns by twice the tilt towards the detector's ``+x`` (``+y``).
    """
    _, u0, v0, _ = nominal_frame(incidence_rad)
    omega = tilt_x_rad * v0 - tilt_y_rad * u0
    angle = float(np.linalg.norm(omega))
    if angle == 0.0:
        return np.eye(3)
    k = omega / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * kx + (1.0 - math.cos(angle)) * (kx @ kx)


def focal_plane_px(
    direction: np.ndarray, basis: np.ndarray, focal_length_px: float, centre_px: tuple[float, float]
) -> tuple[float, float]:
    """Paraxial image point ``(x, y)`` in frame px (float64) of a ray along ``direction`` (lab frame).

    Raises
    ------
    ValueError
        If the ray does not travel into the receiver (``r.a <= 0``).
    """
    ru, rv, ra = basis @ direction
    if ra <= 0.0:
        raise ValueError(f"ray direction {direction.tolist()} does not enter the receiver (r.a = {ra!r})")
    return centre_px[0] + focal_length_px * ru / ra, centre_px[1] + focal_length_px * rv / ra
