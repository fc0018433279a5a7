"""Small-detector scenes shared by the render tests (a 256 x 256 frame costs ~20 ms of noise)."""
from __future__ import annotations

import tomllib
from pathlib import Path

from simulator.scene import Scene, scene_from_dict

SCENES = Path(__file__).resolve().parents[2] / "scenes"
SCENE_49 = SCENES / "wedge-49px.toml"
SCENE_115 = SCENES / "wedge-115px.toml"

#: A 256 x 256 detector with the receiver axis moved so both main spots land on it, off-axis.
SMALL = ["detector.width_px=256", "detector.height_px=256", "receiver.axis_offset_x_urad=100",
         "receiver.axis_offset_y_urad=50", "receiver.full_field_mm=0.5"]
#: The opt-in tables of the paper's scenes.
NOISE_TABLES = ("noise", "background")
POINTING_TABLES = ("jitter", "vibration")


def small_scene(path: Path = SCENE_49, without: tuple[str, ...] = (), overrides: list[str] | None = None,
                adc: bool = True) -> Scene:
    """The scene at ``path`` on the small detector, with the (dotted) tables ``without`` removed."""
    data = tomllib.loads(path.read_text())
    for table in without:
        *parents, leaf = table.split(".")
        node = data
        for part in parents:
            node = node.get(part, {})
        node.pop(leaf, None)
    if not adc:
        data["detector"].pop("adc", None)
    return scene_from_dict(data, SMALL + list(overrides or []), source=str(path))


def quiet_scene(path: Path = SCENE_49, overrides: list[str] | None = None) -> Scene:
    """No noise, no background, no ADC, no pointing: the frame is the expected image."""
    return small_scene(path, NOISE_TABLES + POINTING_TABLES, overrides, adc=False)
