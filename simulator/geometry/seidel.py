"""Local Seidel vector of a spot from the scene's aberration model.

Vectors are ``(S1 spherical, S2 coma, S3 astigmatism, S4 defocus, S5 tilt)`` in radians in the spot
model's basis (``rho^4, rho^3 cos t, rho^2 cos 2t, rho^2, rho cos t``).
"""
from __future__ import annotations

from ..scene.effects import FieldSeidel, StaticSeidel

__all__ = ["field_seidel_vector", "local_seidel"]

ZERO = (0.0, 0.0, 0.0, 0.0, 0.0)


def field_seidel_vector(model: FieldSeidel, field_height: float) -> tuple[float, ...]:
    """Seidel vector at normalised field height ``h`` of the field-dependent model (see ``FieldSeidel``).

    ``W222 h^2 rho^2 cos^2 t = (W222 h^2 / 2) rho^2 cos 2t + (W222 h^2 / 2) rho^2``: half of the
    astigmatism goes to the ``cos 2t`` term and half to defocus.
    """
    h = float(field_height)
    h2 = h * h
    return (
        model.w040_rad,
        model.w131_rad * h,
        0.5 * model.w222_rad * h2,
        (model.w220_rad + 0.5 * model.w222_rad) * h2,
        model.w311_rad * h2 * h,
    )


def local_seidel(
    aberrations: FieldSeidel | StaticSeidel | None, path: str, field_height: float, field_azimuth_rad: float
) -> tuple[tuple[float, ...], float]:
    """``(seidel_rad, azimuth_rad)`` for the spot of ``path`` at ``(h, azimuth)``.

    ``azimuth_rad`` is the rotation of the aberration frame the renderer passes to the spot model: the
    field azimuth for the field-dependent model (``t`` from the meridional direction), 0 for static
    vectors (given in the detector frame) and for no aberrations.
    """
    if aberrations is None:
        return ZERO, 0.0
    if isinstance(aberrations, FieldSeidel):
        return field_seidel_vector(aberrations, field_height), float(field_azimuth_rad)
    if path == "front":
        return tuple(aberrations.front_rad), 0.0
    if path == "rear" or aberrations.ghost_rad is None:
        return tuple(aberrations.rear_rad), 0.0
    return tuple(aberrations.ghost_rad), 0.0
