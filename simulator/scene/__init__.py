"""Scenes: typed, frozen, validated descriptions of the wedge bench, loaded from ``scenes/*.toml``.

``load_scene(path, overrides)`` is the one place scene TOML is parsed. See ``docs/bench.md``.
"""
from .loader import SceneError, apply_overrides, load_scene, parse_overrides, scene_from_dict
from .model import EFFECT_TABLES, Scene

__all__ = ["Scene", "SceneError", "EFFECT_TABLES", "load_scene", "scene_from_dict", "parse_overrides",
           "apply_overrides"]
