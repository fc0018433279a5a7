"""Argument checks shared by the detector modules.

Every check raises ``ValueError`` whose message names the argument, the offending value and the allowed
range, so a bad scene value or a bad array is traced to its source at once.
"""
from __future__ import annotations

import math
from numbers import Real

import numpy as np


def _interval(low: float, high: float, low_open: bool, high_open: bool) -> str:
    left = "(" if low_open or low == -math.inf else "["
    right = ")" if high_open or high == math.inf else "]"
    return f"{left}{low:g}, {high:g}{right}"


def check_scalar(
    name: str,
    value: object,
    low: float = -math.inf,
    high: float = math.inf,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """Return ``value`` as a float after checking that it is a finite real number inside the interval."""
    allowed = _interval(low, high, low_open, high_open)
    if isinstance(value, bool) or not isinstance(value, (Real, np.floating, np.integer)):
        raise ValueError(f"{name} must be a real number in {allowed}; got {value!r}")
    number = float(value)
    below = number <= low if low_open else number < low
    above = number >= high if high_open else number > high
    if not math.isfinite(number) or below or above:
        raise ValueError(f"{name} must be finite and in {allowed}; got {number!r}")
    return number


def check_int(name: str, value: object, low: int, high: int) -> int:
    """Return ``value`` as an int after checking that it is an integer in ``[low, high]``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not low <= value <= high:
        raise ValueError(f"{name} must be an integer in [{low}, {high}]; got {value!r}")
    return int(value)


def check_array(
    name: str,
    value: object,
    low: float = -math.inf,
    high: float = math.inf,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> np.ndarray:
    """Return ``value`` as a float64 array after checking that every element is finite and in range.

    The message reports how many elements fail and the first of them (in C order), which is enough to find
    a NaN pixel in a 2048 x 2048 frame.
    """
    allowed = _interval(low, high, low_open, high_open)
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be a real array with values in {allowed}; got {value!r}") from error
    below = array <= low if low_open else array < low
    above = array >= high if high_open else array > high
    bad = ~np.isfinite(array) | below | above
    if bad.any():
        first = np.unravel_index(int(np.argmax(bad)), array.shape)
        raise ValueError(
            f"{name} must be finite and in {allowed}; {int(bad.sum())} of {array.size} elements are not, "
            f"first at index {tuple(int(i) for i in first)} with value {array[first]!r}"
        )
    return array


def check_generator(name: str, value: object) -> np.random.Generator:
    """Return ``value`` after checking that it is a ``numpy.random.Generator`` (no global RNG is used)."""
    if not isinstance(value, np.random.Generator):
        raise TypeError(f"{name} must be a numpy.random.Generator; got {type(value).__name__}")
    return value


def check_float_dtype(name: str, value: object) -> np.dtype:
    """Return ``value`` as a NumPy dtype after checking that it is float32 or float64."""
    dtype = np.dtype(value)
    if dtype not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"{name} must be float32 or float64; got {dtype}")
    return dtype
