"""``load_scene``: the one place a scene's TOML is parsed, with dotted overrides validated like the file.

An override ``key=value`` names a field by its dotted path (``laser.incidence_deg=30``,
``wedge.glass.type=sellmeier``, ``laser.polarisation=p``); the value is read as a TOML value (numbers,
booleans, ``[1, 2]`` lists, quoted strings) and, when it is not valid TOML, taken as a bare string.
Setting a ``type`` that differs from the table's current one replaces the table by ``{type = ...}``
first, so the new variant starts from its own defaults; every other override is applied after that,
in order. Setting a field of an absent table declares the table (``ghosts.max_order=3`` turns ghosts on).
"""
from __future__ import annotations

import tomllib
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from .model import Scene

__all__ = ["SceneError", "load_scene", "scene_from_dict", "parse_overrides", "apply_overrides"]


class SceneError(ValueError):
    """A scene that cannot be loaded: the message lists each bad field as ``dotted.name = value: reason``."""


def parse_overrides(items: Iterable[str] | Mapping[str, Any] | None) -> dict[str, Any]:
    """Turn ``["a.b=1", ...]`` (or a mapping ``{"a.b": 1}``) into ``{"a.b": value}``, values parsed as TOML."""
    if items is None:
        return {}
    if isinstance(items, Mapping):
        return {str(k): v for k, v in items.items()}
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = str(item).partition("=")
        key = key.strip()
        if not sep or not key or any(not part for part in key.split(".")):
            raise SceneError(f"override {item!r} must look like dotted.key=value")
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        out[key] = value
    return out


def _set(data: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    node = data
    for i, part in enumerate(parts[:-1]):
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise SceneError(f"override {key}: {'.'.join(parts[: i + 1])} is a value, not a table")
        node = child
    node[parts[-1]] = value


def _get(data: dict[str, Any], parts: list[str]) -> Any:
    node: Any = data
    for part in parts:
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def apply_overrides(data: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Return a deep copy of ``data`` with the dotted ``overrides`` applied (type switches first)."""
    result = _deep_copy(data)
    for key, value in overrides.items():
        parts = key.split(".")
        if parts[-1] == "type" and len(parts) > 1:
            table = _get(result, parts[:-1])
            if not isinstance(table, dict) or table.get("type") != value:
                _set(result, ".".join(parts[:-1]), {"type": value})
    for key, value in overrides.items():
        _set(result, key, value)
    return result


def _deep_copy(data: Any) -> Any:
    if isinstance(data, Mapping):
        return {k: _deep_copy(v) for k, v in data.items()}
    if isinstance(data, list):
        return [_deep_copy(v) for v in data]
    return data


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in typing.get_args(annotation) for m in _models_in(arg)]


def _dotted(loc: tuple[Any, ...]) -> str:
    """Dotted field name of a pydantic error location, without the variant tags of tagged unions."""
    names: list[str] = []
    model: type[BaseModel] | None = Scene
    variants: dict[str, type[BaseModel]] | None = None
    for part in loc:
        if variants is not None:
            model, variants = variants.get(str(part)), None
            continue
        names.append(f"[{part}]" if isinstance(part, int) else f".{part}")
        field = model.model_fields.get(part) if model is not None and isinstance(part, str) else None
        models = _models_in(field.annotation) if field is not None else []
        if len(models) > 1:
            variants = {typing.get_args(m.model_fields["type"].annotation)[0]: m for m in models}
        model = models[0] if len(models) == 1 else None
    return "".join(names).lstrip(".") or "<scene>"


def _format(error: ValidationError, source: str, overridden: set[str]) -> str:
    lines = []
    for item in error.errors():
        name = _dotted(tuple(item["loc"]))
        msg = item["msg"].removeprefix("Value error, ")
        if item["type"] == "missing":
            lines.append(f"  {name}: required field is missing")
            continue
        if msg.startswith(("unknown key", "must be a table")):
            if name == "<scene>":
                lines.append("  " + msg.replace("key(s)", "table(s)").replace("valid keys", "valid tables"))
            else:
                lines.append(f"  [{name}] {msg}")
            continue
        where = " (from an override)" if name in overridden else ""
        lines.append(f"  {name} = {item.get('input')!r}{where}: {msg}")
    return f"invalid scene {source}:\n" + "\n".join(lines)


def scene_from_dict(
    data: Mapping[str, Any], overrides: Iterable[str] | Mapping[str, Any] | None = None, source: str = "<dict>"
) -> Scene:
    """Validate parsed scene ``data`` (after ``overrides``) into a frozen :class:`Scene`.

    Raises
    ------
    SceneError
        Listing every bad field as ``dotted.name = value: reason`` (allowed range or valid keys/types).
    """
    parsed = parse_overrides(overrides)
    resolved = apply_overrides(data, parsed)
    try:
        return Scene.model_validate(resolved)
    except ValidationError as error:
        raise SceneError(_format(error, source, set(parsed))) from None


def load_scene(path: str | Path, overrides: Iterable[str] | Mapping[str, Any] | None = None) -> Scene:
    """Load and validate the scene file ``path`` (TOML), with optional dotted ``overrides``.

    Parameters
    ----------
    path : str or Path
        A ``scenes/*.toml`` file.
    overrides : iterable of ``"dotted.key=value"`` strings, or mapping ``{"dotted.key": value}``, optional
        Applied to the parsed file before validation, so they meet exactly the same checks.

    Returns
    -------
    Scene
        Typed, frozen; ``scene.scene_hash`` identifies the resolved content.
    """
    path = Path(path)
    try:
        with path.open("rb") as handle:
            data = tomllib.load(handle)
    except tomllib.TOMLDecodeError as error:
        raise SceneError(f"scene {path} is not valid TOML: {error}") from None
    except UnicodeDecodeError as error:
        raise SceneError(f"scene {path} is not a TOML text file (not UTF-8: {error}); pass a scenes/*.toml file") from None
    return scene_from_dict(data, overrides, source=str(path))
