"""Validated field types and the strict base table shared by every scene section.

Every number in a scene goes through :func:`number` or :func:`integer`, so a bad value fails with its
allowed range in the message, e.g. ``must be in (0, inf); got -3.0``; the loader adds the dotted field
name. Every table rejects unknown keys and lists the valid ones.
"""
from __future__ import annotations

import math
from typing import Annotated, Any

from pydantic import BaseModel, BeforeValidator, ConfigDict, model_validator

__all__ = ["Table", "number", "integer", "seidel_vector"]


def _interval(lo: float, hi: float, lo_open: bool, hi_open: bool) -> str:
    def show(v: float) -> str:
        return "inf" if v == math.inf else "-inf" if v == -math.inf else repr(v)

    return f"{'(' if lo_open else '['}{show(lo)}, {show(hi)}{')' if hi_open else ']'}"


def number(lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False, hi_open: bool = False):
    """A finite float in the given interval (ints are accepted and converted, bools and strings are not)."""
    lo_open = lo_open or lo == -math.inf
    hi_open = hi_open or hi == math.inf
    allowed = _interval(lo, hi, lo_open, hi_open)

    def check(value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"must be a number in {allowed}; got {value!r}")
        v = float(value)
        ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
        if not ok:
            raise ValueError(f"must be in {allowed}; got {value!r}")
        return v

    return Annotated[float, BeforeValidator(check)]


def integer(lo: int, hi: int):
    """An integer in ``[lo, hi]`` (floats and bools are rejected)."""

    def check(value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise ValueError(f"must be an integer in [{lo}, {hi}]; got {value!r}")
        return value

    return Annotated[int, BeforeValidator(check)]


def _seidel(value: Any) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != 5:
        raise ValueError(f"must be a list of 5 numbers [S1, S2, S3, S4, S5] in radians; got {value!r}")
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            raise ValueError(f"must hold 5 finite numbers (radians); got {value!r}")
        out.append(float(v))
    return tuple(out)


#: Five Seidel coefficients ``[S1 spherical, S2 coma, S3 astigmatism, S4 defocus, S5 tilt]`` in radians.
seidel_vector = Annotated[tuple[float, float, float, float, float], BeforeValidator(_seidel)]


class Table(BaseModel):
    """Base of every scene table: frozen, and unknown keys fail with the list of valid ones."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any) -> Any:
        if isinstance(data, dict):
            unknown = sorted(set(data) - set(cls.model_fields))
            if unknown:
                raise ValueError(
                    f"unknown key(s) {', '.join(unknown)}; valid keys: {', '.join(sorted(cls.model_fields))}"
                )
        elif not isinstance(data, BaseModel):
            raise ValueError(f"must be a table; got {data!r}")
        return data
