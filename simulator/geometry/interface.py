"""Float64 reflection, refraction and Fresnel amplitudes at a plane interface, with the field's polarisation.

The beam's field is a complex 3-vector ``E`` scaled so that ``|E|^2`` is its power relative to the
incident beam. At an interface with unit normal ``n`` (any orientation) between indices ``n1`` (incident
side) and ``n2``, the s direction is ``s = (d x n) / |d x n|`` and p directions are ``p = s x d`` for the
incident and the outgoing direction alike. With that convention the closed forms are::

    r_s = (n1 cos i - n2 cos t) / (n1 cos i + n2 cos t)      t_s = 2 n1 cos i / (n1 cos i + n2 cos t)
    r_p = (n2 cos i - n1 cos t) / (n2 cos i + n1 cos t)      t_p = 2 n1 cos i / (n2 cos i + n1 cos t)

and transmitted amplitudes carry ``sqrt(n2 cos t / (n1 cos i))`` so that powers follow directly
(``R + T = 1`` without loss). At normal incidence any ``s`` perpendicular to ``d`` gives the same outgoing field.
"""
from __future__ import annotations

import numpy as np

__all__ = ["reflect", "refract", "fresnel_coefficients", "fresnel_powers", "through_interface"]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def reflect(d: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Mirror direction ``d`` at a plane with unit normal ``n`` (either orientation): ``d - 2 (d.n) n``."""
    return _unit(d - 2.0 * np.dot(d, n) * n)


def refract(d: np.ndarray, n: np.ndarray, n1: float, n2: float) -> np.ndarray:
    """Snell refraction of unit ``d`` from index ``n1`` into ``n2`` through a plane with unit normal ``n``.

    Raises
    ------
    ValueError
        On total internal reflection (no transmitted ray).
    """
    m = n if np.dot(d, n) < 0.0 else -n
    cos_i = -np.dot(d, m)
    eta = n1 / n2
    k = 1.0 - eta * eta * (1.0 - cos_i * cos_i)
    if k < 0.0:
        raise ValueError(f"total internal reflection: incidence {np.degrees(np.arccos(cos_i))!r} deg, n1={n1}, n2={n2}")
    return _unit(eta * d + (eta * cos_i - np.sqrt(k)) * m)


def fresnel_coefficients(cos_i: float, n1: float, n2: float) -> tuple[complex, complex, complex, complex]:
    """``(r_s, r_p, tau_s, tau_p)``: amplitude coefficients, ``tau`` including the power factor.

    ``cos_i`` is the cosine of the incidence angle (>= 0). Under total internal reflection the
    reflection coefficients are complex with modulus 1 and ``tau`` is 0.
    """
    sin2_t = (n1 / n2) ** 2 * (1.0 - cos_i * cos_i)
    cos_t = np.sqrt(complex(1.0 - sin2_t))
    rs = (n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t)
    rp = (n2 * cos_i - n1 * cos_t) / (n2 * cos_i + n1 * cos_t)
    if sin2_t >= 1.0:
        return complex(rs), complex(rp), 0j, 0j
    ts = 2.0 * n1 * cos_i / (n1 * cos_i + n2 * cos_t)
    tp = 2.0 * n1 * cos_i / (n2 * cos_i + n1 * cos_t)
    factor = np.sqrt((n2 * cos_t.real) / (n1 * cos_i)) if cos_i > 0.0 else 0.0
    return complex(rs), complex(rp), complex(ts * factor), complex(tp * factor)


def fresnel_powers(incidence_rad: float, n1: float, n2: float) -> tuple[float, float, float, float]:
    """Closed-form ``(R_s, R_p, T_s, T_p)`` power coefficients at ``incidence_rad`` from ``n1`` into ``n2``."""
    rs, rp, ts, tp = fresnel_coefficients(float(np.cos(incidence_rad)), n1, n2)
    return abs(rs) ** 2, abs(rp) ** 2, abs(ts) ** 2, abs(tp) ** 2


def through_interface(
    field: np.ndarray, d: np.ndarray, n: np.ndarray, n1: float, n2: float, transmit: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Carry the field ``E`` of a ray with direction ``d`` across (``transmit``) or off an interface.

    Parameters
    ----------
    field : complex ndarray (3,)
        Field vector perpendicular to ``d``, ``|E|^2`` = relative power.
    d : ndarray (3,)
        Unit direction (float64).
    n : ndarray (3,)
        Unit normal of the interface (float64, either orientation).
    n1, n2 : float
        Index on the incident side and on the other side.
    transmit : bool
        Refract into ``n2`` when true, reflect back into ``n1`` otherwise.

    Returns
    -------
    (field_out, d_out)
    """
    cos_i = abs(float(np.dot(d, n)))
    cross = np.cross(d, n)
    if np.linalg.norm(cross) > 1e-12:
        s = _unit(cross)
    else:
        # Normal incidence: any s perpendicular to d gives the same field (r_p = -r_s, p_out = -p_in).
        s = _unit(np.cross(d, (1.0, 0.0, 0.0) if abs(d[0]) < 0.9 else (0.0, 1.0, 0.0)))
    p_in = np.cross(s, d)
    e_s, e_p = np.dot(field, s), np.dot(field, p_in)
    rs, rp, ts, tp = fresnel_coefficients(cos_i, n1, n2)
    if transmit:
        d_out = refract(d, n, n1, n2)
        a_s, a_p = ts * e_s, tp * e_p
    else:
        d_out = reflect(d, n)
        a_s, a_p = rs * e_s, rp * e_p
    return a_s * s + a_p * np.cross(s, d_out), d_out
