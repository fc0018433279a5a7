"""Frame units: ADU (after the detector's gain stage) to photo-electrons.

The detector (``simulator.detector``) converts charge to ADU as ``adu = e / gain_e_per_adu + offset_adu``;
the inverse here is ``e = (adu - offset_adu) * gain_e_per_adu``. ADC quantisation is not undone (it
cannot be): a code stands for the centre of its 1 ADU bin, ``gain_e_per_adu`` e- wide.
"""
from __future__ import annotations

import math

import numpy as np

from .background import check_frame

__all__ = ["adu_to_electrons", "frame_to_electrons"]


def adu_to_electrons(frame, gain_e_per_adu: float, offset_adu: float = 0.0) -> np.ndarray:
    """Photo-electrons from ADU: ``(frame - offset_adu) * gain_e_per_adu``, float64.

    Parameters
    ----------
    frame : array_like, any 2-D shape
        Image in ADU, finite.
    gain_e_per_adu : float
        Conversion gain in e- per ADU, finite and > 0 (``detector.adc.gain_e_per_adu``).
    offset_adu : float
        Bias level in ADU, finite and >= 0 (``detector.adc.offset_adu``).

    Returns
    -------
    numpy.ndarray, float64
        Image in e-; a new array.
    """
    array = check_frame(frame)
    if isinstance(gain_e_per_adu, bool) or not isinstance(gain_e_per_adu, (int, float, np.floating)) or not (
            math.isfinite(gain_e_per_adu) and gain_e_per_adu > 0):
        raise ValueError(f"gain_e_per_adu must be finite and in (0, inf) e-/ADU; got {gain_e_per_adu!r}")
    if isinstance(offset_adu, bool) or not isinstance(offset_adu, (int, float, np.floating)) or not (
            math.isfinite(offset_adu) and offset_adu >= 0):
        raise ValueError(f"offset_adu must be finite and in [0, inf) ADU; got {offset_adu!r}")
    return (np.asarray(array, dtype=np.float64) - float(offset_adu)) * float(gain_e_per_adu)


def frame_to_electrons(frame, scene) -> np.ndarray:
    """A rendered frame of ``scene`` in photo-electrons, float64.

    With ``[detector.adc]`` the renderer's frames are in ADU and are converted with the table's
    ``gain_e_per_adu`` and ``offset_adu``; without it they are already in e- and come back as a float64
    copy.
    """
    adc = scene.detector.adc
    if adc is None:
        return np.array(check_frame(frame), dtype=np.float64)
    return adu_to_electrons(frame, adc.gain_e_per_adu, adc.offset_adu)
