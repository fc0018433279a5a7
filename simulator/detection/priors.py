"""Calibration priors: the Seidel vectors a bench's calibration gives at detected field points.

The estimators take priors as ``(B, 5)`` Seidel coefficients in radians ``[S1 spherical, S2 coma,
S3 astigmatism, S4 defocus, S5 tilt]`` in the spot model's basis. How the field azimuth is carried:

- field-dependent model (``[aberrations] type = "field_seidel"``): the vector is in the spot's
  meridional frame (``t = 0`` along the field radius) and ``azimuth_rad`` is the field azimuth
  ``atan2(y - cy, x - cx)`` by which the spot model rotates that frame into the detector's. A window is
  a translation of the frame, so its axes are the detector's and the same azimuth holds there.
- static per-spot vectors (``type = "static"``): given in the detector frame; azimuth 0.
- no aberrations: zeros, azimuth 0.

An estimator that evaluates the spot model (MLE, the Cramer-Rao bound) must pass ``azimuth_rad`` on to
``SpotModel(seidel, centres, azimuth_rad)``; one that takes only the five numbers (the network, trained
with azimuth 0) sees the unrotated vector, which matches the window only where the azimuth is 0.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..geometry.seidel import field_seidel_vector
from ..scene.effects import FieldSeidel

__all__ = ["CALIBRATED_RELATIVE_ERROR", "CalibrationPriors", "field_points", "calibration_priors"]

#: Relative error of an interferometric calibration (about 1 % per coefficient) for "calibrated" priors.
CALIBRATED_RELATIVE_ERROR = 0.01


class CalibrationPriors(NamedTuple):
    """Priors at B field points (unpacks as ``seidel, azimuth_rad, field_height``).

    Attributes
    ----------
    seidel : numpy.ndarray, float64, shape (B, 5)
        ``[S1 .. S5]`` in radians, in the frame that ``azimuth_rad`` rotates into the detector's.
    azimuth_rad : numpy.ndarray, float64, shape (B,)
        Rotation of the aberration frame for the spot model (see the module notes).
    field_height : numpy.ndarray, float64, shape (B,)
        Normalised field height ``h`` of each point (1 at ``receiver.full_field_mm``).
    """

    seidel: np.ndarray
    azimuth_rad: np.ndarray
    field_height: np.ndarray


def _positions(positions) -> np.ndarray:
    arr = np.asarray(positions, dtype=np.float64)
    if arr.ndim == 1 and arr.shape == (2,):
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"positions must have shape (B, 2) of frame (x, y) px; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("positions must be finite frame (x, y) px; got NaN or infinite values")
    return arr


def field_points(scene, positions) -> tuple[np.ndarray, np.ndarray]:
    """Normalised field height and azimuth of frame positions, as the geometry's trace defines them.

    ``h = |(x, y) - (cx, cy)| * pitch / full_field`` with ``(cx, cy) = ((width - 1) / 2, (height - 1) / 2)``
    (the receiver axis) and ``full_field = receiver.full_field_mm`` or the detector's half-diagonal;
    ``azimuth = atan2(y - cy, x - cx)`` (0 on the axis). Positions are measured (distorted) frame px, as
    the trace reports them.

    Returns
    -------
    (field_height, azimuth_rad) : float64 arrays of shape (B,)
    """
    xy = _positions(positions)
    det, rx = scene.detector, scene.receiver
    pitch_mm = det.pitch_um * 1e-3
    full_field_mm = rx.full_field_mm if rx.full_field_mm is not None else (
        0.5 * pitch_mm * math.hypot(det.width_px, det.height_px))
    dx = xy[:, 0] - 0.5 * (det.width_px - 1)
    dy = xy[:, 1] - 0.5 * (det.height_px - 1)
    h = np.hypot(dx, dy) * pitch_mm / full_field_mm
    azimuth = np.where(h > 0.0, np.arctan2(dy, dx), 0.0)
    return h, azimuth


def calibration_priors(scene, positions, rng: np.random.Generator | None = None, relative_error: float = 0.0,
                       *, paths=None) -> CalibrationPriors:
    """Seidel priors at detected positions from the scene's calibration, optionally with calibration error.

    Parameters
    ----------
    scene : simulator.scene.Scene
        The bench; its ``[aberrations]`` table is the calibration.
    positions : array_like, shape (B, 2)
        Detected (coarse) spot positions ``(x, y)`` in frame px.
    rng : numpy.random.Generator, optional
        Source of the calibration error; required when ``relative_error > 0``.
    relative_error : float
        Relative standard error per coefficient, in [0, 1]: ``S_i (1 + relative_error * eps_i)`` with
        independent ``eps_i ~ N(0, 1)`` (drawn as a (B, 5) array in C order). 0 gives the exact model
        (label such priors "exact"); use :data:`CALIBRATED_RELATIVE_ERROR` (0.01) for priors as a real
        interferometer would give them.
    paths : sequence of str, optional
        Path label per position (``"front"``, ``"rear"``, ``"ghost{k}"``); required for static vectors,
        ignored by the field-dependent model.

    Returns
    -------
    CalibrationPriors
        ``(seidel (B, 5), azimuth_rad (B,), field_height (B,))``, float64; see the module notes for the
        azimuth. A field-dependent prior at a detected position differs from the one at the paraxial
        truth by the model's field gradient times the detection error (tiny at 0.5 px).
    """
    xy = _positions(positions)
    if isinstance(relative_error, bool) or not isinstance(relative_error, (int, float, np.floating)) or not (
            math.isfinite(relative_error) and 0.0 <= relative_error <= 1.0):
        raise ValueError(f"relative_error must be a number in [0, 1]; got {relative_error!r}")
    if relative_error > 0.0 and not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator when relative_error > 0; got {rng!r}")
    n = xy.shape[0]
    h, azimuth = field_points(scene, xy)
    model = scene.aberrations
    if model is None:
        seidel = np.zeros((n, 5))
        azimuth = np.zeros(n)
    elif isinstance(model, FieldSeidel):
        seidel = np.array([field_seidel_vector(model, float(hk)) for hk in h], dtype=np.float64).reshape(n, 5)
    else:
        if paths is None or len(paths) != n:
            raise ValueError(f"paths must give one path label per position ({n}) for static Seidel vectors; "
                             f"got {paths!r}")
        table = {"front": model.front_rad, "rear": model.rear_rad}
        ghost = model.ghost_rad if model.ghost_rad is not None else model.rear_rad
        rows = []
        for k, path in enumerate(paths):
            if not isinstance(path, str) or not (path in table or path.startswith("ghost")):
                raise ValueError(f"paths[{k}] must be 'front', 'rear' or 'ghost<k>'; got {path!r}")
            rows.append(table.get(path, ghost))
        seidel = np.array(rows, dtype=np.float64).reshape(n, 5)
        azimuth = np.zeros(n)
    if relative_error > 0.0:
        seidel = seidel * (1.0 + relative_error * rng.standard_normal((n, 5)))
    return CalibrationPriors(seidel=seidel, azimuth_rad=np.asarray(azimuth, dtype=np.float64), field_height=h)
