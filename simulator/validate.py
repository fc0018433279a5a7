"""The one layer of argument and configuration checks (``docs/reliability.md``).

Every configuration object of the package (the frozen dataclasses of the optics, detector, detection,
data-set, network, estimator and evaluation stages) checks its fields in ``__post_init__`` with these
functions and nothing else; the scenes do the same through their pydantic models. A failed check raises
:class:`simulator.errors.UsageError` (a ``ValueError``, so ``except ValueError`` keeps working) whose
message has one form::

    NAME = VALUE: must be ALLOWED

(the form the pydantic models of the scenes, manifests and frame truth report too), naming the field, the
offending value and the allowed range or set, so that a bad scene value, option or
array is traced to its source at once and the command line can print it as its one-line error. Each check
returns the value converted to the type the caller stores (``float``, ``int``, ``bool``, a tuple or a
float64 array), so a ``__post_init__`` reads as a list of field declarations.
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from numbers import Integral, Real
from typing import Any, TypeVar

import numpy as np

from .errors import UsageError

__all__ = ["fail", "number", "integer", "flag", "choice", "instance", "number_range", "array", "generator",
           "float_dtype"]

T = TypeVar("T")


def fail(name: str, allowed: str, value: Any) -> UsageError:
    """The :class:`UsageError` for field ``name`` holding ``value`` where ``allowed`` was expected (raise it).

    For checks that need a relation between fields, e.g. ``raise fail("translation_px", "in [0, window/2 = 16)", t)``.
    """
    return UsageError(f"{name} = {value!r}: must be {allowed}")


def _interval(low: float, high: float, low_open: bool, high_open: bool) -> str:
    left = "(" if low_open or low == -math.inf else "["
    right = ")" if high_open or high == math.inf else "]"
    return f"{left}{low:g}, {high:g}{right}"


def _is_real(value: Any) -> bool:
    return not isinstance(value, (bool, np.bool_)) and isinstance(value, (Real, np.floating, np.integer))


def _is_integer(value: Any) -> bool:
    return not isinstance(value, (bool, np.bool_)) and isinstance(value, (Integral, np.integer))


def number(name: str, value: Any, low: float = -math.inf, high: float = math.inf, *, low_open: bool = False,
           high_open: bool = False) -> float:
    """``value`` as a float after checking that it is a finite real number in the interval (bounds closed
    unless ``low_open`` / ``high_open``; an infinite bound is always open)."""
    allowed = f"a finite real number in {_interval(low, high, low_open, high_open)}"
    if not _is_real(value):
        raise fail(name, allowed, value)
    x = float(value)
    below = x <= low if low_open else x < low
    above = x >= high if high_open else x > high
    if not math.isfinite(x) or below or above:
        raise fail(name, allowed, value)
    return x


def integer(name: str, value: Any, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an int after checking that it is an integer (not a bool) in ``[low, high]``; a missing
    bound is unbounded."""
    lo = "-inf" if low is None else str(low)
    hi = "inf" if high is None else str(high)
    allowed = f"an integer in [{lo}, {hi}]" if high is not None else f"an integer >= {lo}"
    if low is None and high is None:
        allowed = "an integer"
    if not _is_integer(value) or (low is not None and value < low) or (high is not None and value > high):
        raise fail(name, allowed, value)
    return int(value)


def flag(name: str, value: Any) -> bool:
    """``value`` as a bool after checking that it is ``True`` or ``False`` (a NumPy bool counts; 0/1 do
    not, so a misplaced number is caught)."""
    if not isinstance(value, (bool, np.bool_)):
        raise fail(name, "true or false", value)
    return bool(value)


def choice(name: str, value: Any, allowed: Iterable[T]) -> T:
    """``value`` after checking that it is one of ``allowed``."""
    options = tuple(allowed)
    if isinstance(value, (bool, np.bool_)) and not any(isinstance(o, bool) for o in options):
        raise fail(name, f"one of {options}", value)
    try:
        ok = value in options
    except TypeError:
        ok = False
    if not ok:
        raise fail(name, f"one of {options}", value)
    return value


def instance(name: str, value: Any, cls: type[T] | tuple[type, ...], *, optional: bool = False) -> T | None:
    """``value`` after checking that it is an instance of ``cls`` (or ``None`` when ``optional``)."""
    if value is None and optional:
        return None
    if not isinstance(value, cls):
        names = " or ".join(c.__name__ for c in (cls if isinstance(cls, tuple) else (cls,)))
        raise fail(name, f"{'None or ' if optional else ''}a {names}", value)
    return value


def number_range(name: str, value: Any, low: float = -math.inf, high: float = math.inf, *,
                 low_open: bool = False) -> tuple[float, float]:
    """``value`` as a ``(lo, hi)`` float tuple after checking it is two finite numbers with
    ``low <= lo <= hi <= high`` (``low < lo`` when ``low_open``)."""
    allowed = f"two numbers lo <= hi in {_interval(low, high, low_open, False)}"
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise fail(name, allowed, value) from None
    if not (_is_real(lo) and _is_real(hi)):
        raise fail(name, allowed, value)
    lo, hi = float(lo), float(hi)
    below = lo <= low if low_open else lo < low
    if not (math.isfinite(lo) and math.isfinite(hi)) or below or hi > high or lo > hi:
        raise fail(name, allowed, value)
    return lo, hi


def array(name: str, value: Any, low: float = -math.inf, high: float = math.inf, *, low_open: bool = False,
          high_open: bool = False) -> np.ndarray:
    """``value`` as a float64 array after checking that every element is finite and in range.

    The message reports how many elements fail and the first of them (in C order), which is enough to find
    a NaN pixel in a 2048 x 2048 frame.
    """
    allowed = _interval(low, high, low_open, high_open)
    try:
        values = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise fail(name, f"a real array with values in {allowed}", value) from error
    below = values <= low if low_open else values < low
    above = values >= high if high_open else values > high
    bad = ~np.isfinite(values) | below | above
    if bad.any():
        first = np.unravel_index(int(np.argmax(bad)), values.shape)
        raise UsageError(
            f"{name} = array of shape {values.shape}: must be finite and in {allowed}; {int(bad.sum())} of "
            f"{values.size} elements are not, first at index {tuple(int(i) for i in first)} with value "
            f"{values[first]!r}"
        )
    return values


def generator(name: str, value: Any) -> np.random.Generator:
    """``value`` after checking that it is a ``numpy.random.Generator`` (no global RNG is used).

    Raises ``TypeError``: passing anything else is a programming error, not a bad setting.
    """
    if not isinstance(value, np.random.Generator):
        raise TypeError(f"{name} = {type(value).__name__} object: must be a numpy.random.Generator")
    return value


def float_dtype(name: str, value: Any) -> np.dtype:
    """``value`` as a NumPy dtype after checking that it is float32 or float64."""
    try:
        dtype = np.dtype(value)
    except TypeError:
        raise fail(name, "float32 or float64", value) from None
    if dtype not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise fail(name, "float32 or float64", dtype)
    return dtype
