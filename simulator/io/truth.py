"""The truth a frame carries: what the renderer put into it, as exact JSON.

A frame's truth is a JSON object with at least these fields (extra fields are kept as they are)::

    {
      "scene_hash": str,          # identifies the scene (and overrides) the frame was rendered from
      "seed": int,                # the campaign seed; frame randomness derives from (seed, frame_index)
      "frame_index": int,         # >= 0
      "software_version": str,    # version of the package that rendered the frame
      "spots": [                  # one entry per spot, in the renderer's order
        {
          "path": str,            # path label, e.g. "front", "rear", "ghost-2"
          "position_px": [x, y],  # paraxial image point in frame pixels, float64; x = column, y = row,
                                  # pixel centres at integers
          "seidel_rad": [S1, S2, S3, S4, S5],  # local Seidel vector, radians at the pupil edge
          "power": float          # relative power of the spot (>= 0), as the renderer defines it
        }, ...
      ]
    }

Floats are written with Python's ``repr`` precision, so every float64 value reads back bit for bit;
an EXR float attribute would have rounded it to float32 (1000.37 comes back as 1000.36999512).
NaN and infinities are rejected: JSON has no spelling for them.
"""
from __future__ import annotations

import importlib.metadata
import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = [
    "REQUIRED_FIELDS",
    "SPOT_FIELDS",
    "software_version",
    "normalise_truth",
    "truth_to_json",
    "truth_from_json",
]

REQUIRED_FIELDS = ("scene_hash", "seed", "frame_index", "software_version", "spots")
SPOT_FIELDS = ("path", "position_px", "seidel_rad", "power")


def software_version() -> str:
    """The installed ``doublespot`` version, or ``"0+unknown"`` when the package is not installed."""
    try:
        return importlib.metadata.version("doublespot")
    except importlib.metadata.PackageNotFoundError:
        return "0+unknown"


def _plain(value: Any, where: str) -> Any:
    """Convert numpy scalars/arrays and tuples to JSON types; reject non-finite floats."""
    if isinstance(value, Mapping):
        out = {}
        for key, item in value.items():
            if not isinstance(key, str):
                raise ValueError(f"truth key {where}.{key!r} must be a str, got {type(key).__name__}")
            out[key] = _plain(item, f"{where}.{key}")
        return out
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(item, f"{where}[{k}]") for k, item in enumerate(value)]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"truth field {where}={value!r} must be finite (JSON has no NaN or inf)")
        return value
    if value is None or isinstance(value, str):
        return value
    raise ValueError(f"truth field {where} has type {type(value).__name__}; allowed: str, int, float, "
                     "bool, None, lists, dicts and numpy scalars/arrays of those")


def _int_field(truth: Mapping, key: str) -> None:
    value = truth[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"truth field {key}={value!r} must be an int >= 0")


def _vector_field(spot: Mapping, key: str, length: int, where: str) -> None:
    value = spot[key]
    if (not isinstance(value, list) or len(value) != length
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise ValueError(f"truth field {where}.{key}={value!r} must be {length} finite numbers")


def normalise_truth(truth: Mapping[str, Any]) -> dict[str, Any]:
    """Validate a frame's truth and return it as plain JSON types.

    ``software_version`` is filled in with :func:`software_version` when absent; every other required
    field must be present (see the module docstring for the schema).

    Raises
    ------
    ValueError
        Naming the first missing or invalid field and its value.
    """
    if not isinstance(truth, Mapping):
        raise ValueError(f"truth must be a mapping, got {type(truth).__name__}")
    out = _plain(truth, "truth")
    out.setdefault("software_version", software_version())
    missing = [key for key in REQUIRED_FIELDS if key not in out]
    if missing:
        raise ValueError(f"truth lacks the fields {missing}; required: {list(REQUIRED_FIELDS)}")
    for key in ("scene_hash", "software_version"):
        if not isinstance(out[key], str) or not out[key]:
            raise ValueError(f"truth field {key}={out[key]!r} must be a non-empty str")
    _int_field(out, "seed")
    _int_field(out, "frame_index")
    if not isinstance(out["spots"], list):
        raise ValueError(f"truth field spots={out['spots']!r} must be a list of spot mappings")
    for k, spot in enumerate(out["spots"]):
        where = f"spots[{k}]"
        if not isinstance(spot, dict):
            raise ValueError(f"truth field {where}={spot!r} must be a mapping")
        missing = [key for key in SPOT_FIELDS if key not in spot]
        if missing:
            raise ValueError(f"truth field {where} lacks {missing}; required: {list(SPOT_FIELDS)}")
        if not isinstance(spot["path"], str) or not spot["path"]:
            raise ValueError(f"truth field {where}.path={spot['path']!r} must be a non-empty str")
        _vector_field(spot, "position_px", 2, where)
        _vector_field(spot, "seidel_rad", 5, where)
        power = spot["power"]
        if isinstance(power, bool) or not isinstance(power, (int, float)) or power < 0:
            raise ValueError(f"truth field {where}.power={power!r} must be a number >= 0")
    return out


def truth_to_json(truth: Mapping[str, Any]) -> str:
    """Validate ``truth`` (:func:`normalise_truth`) and return compact JSON with sorted keys."""
    return json.dumps(normalise_truth(truth), sort_keys=True, separators=(",", ":"), allow_nan=False)


def truth_from_json(text: str) -> dict[str, Any]:
    """Parse truth JSON written by :func:`truth_to_json` (floats come back bit for bit)."""
    truth = json.loads(text)
    if not isinstance(truth, dict):
        raise ValueError(f"truth JSON must hold an object, got {type(truth).__name__}")
    return truth
