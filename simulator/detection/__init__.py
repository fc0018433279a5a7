"""Detection: find the spots of a full frame (OpenCV), cut estimator windows, attach calibration priors.

``detect_spots(frame, scene_or_params, window=32)`` -> :class:`Detection` (spots by flux, main/ghost,
front/rear, edge/saturation/merge flags); ``cut_windows(frame, centres, window)`` -> ``(windows,
origins)``; ``calibration_priors(scene, positions, rng, relative_error)`` -> ``(seidel, azimuth_rad,
field_height)``; ``adu_to_electrons`` / ``frame_to_electrons`` for frame units. See ``docs/detection.md``.
"""
from .background import estimate_background
from .config import DEFAULT_GHOST_FLUX_RATIO, DetectionParams, ExpectedLayout, ExpectedSpot, params_from_scene
from .priors import CALIBRATED_RELATIVE_ERROR, CalibrationPriors, calibration_priors, field_points
from .spots import DetectedSpot, Detection, detect_spots
from .units import adu_to_electrons, frame_to_electrons
from .windows import cut_windows, window_origins

__all__ = [
    "CALIBRATED_RELATIVE_ERROR", "CalibrationPriors", "DEFAULT_GHOST_FLUX_RATIO", "DetectedSpot", "Detection",
    "DetectionParams", "ExpectedLayout", "ExpectedSpot", "adu_to_electrons", "calibration_priors", "cut_windows",
    "detect_spots", "estimate_background", "field_points", "frame_to_electrons", "params_from_scene",
    "window_origins",
]
