"""Scene files: every one loads; every bad value, key, table or type fails with a message that says why."""
from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import pytest
from pydantic import ValidationError

from simulator.scene import EFFECT_TABLES, SceneError, load_scene, scene_from_dict

SCENES = Path(__file__).resolve().parents[2] / "scenes"
SCENE_FILES = sorted(SCENES.glob("*.toml"))
BASE = SCENES / "wedge-49px.toml"


def _keys(table: dict, prefix: str = "") -> list[str]:
    out = []
    for key, value in table.items():
        out.append(prefix + key)
        if isinstance(value, dict):
            out += _keys(value, prefix + key + ".")
    return out


def test_scene_directory_holds_the_paper_scenes() -> None:
    assert {p.stem for p in SCENE_FILES} >= {"wedge-49px", "wedge-115px"}


@pytest.mark.parametrize("path", SCENE_FILES, ids=lambda p: p.stem)
def test_every_scene_file_loads_and_types_no_spacing(path: Path) -> None:
    scene = load_scene(path)
    assert scene.scene.name == path.stem
    assert re.fullmatch(r"[0-9a-f]{64}", scene.scene_hash)
    assert not [k for k in _keys(tomllib.loads(path.read_text())) if "spacing" in k]  # spacing comes from geometry
    with pytest.raises(ValidationError):
        scene.laser.incidence_deg = 3.0  # frozen


def test_paper_values() -> None:
    s49, s115 = load_scene(SCENES / "wedge-49px.toml"), load_scene(SCENES / "wedge-115px.toml")
    assert (s49.wedge.angle_urad, s115.wedge.angle_urad) == (35.84, 83.94)
    assert (s49.sequence.frames, s115.sequence.frames) == (1738, 1797)
    for s in (s49, s115):
        assert s.laser.wavelength_nm == 1064.4 and s.wedge.glass.index == 1.458464
        assert (s.receiver.aperture_mm, s.receiver.focal_length_mm) == (600.0, 2578.0)
        assert (s.detector.width_px, s.detector.height_px, s.detector.pitch_um) == (2048, 2048, 5.5)
        assert s.detector.frame_rate_hz == 9.0 and s.ambient.type == "vacuum"
    assert s49.sequence.seed != s115.sequence.seed


@pytest.mark.parametrize(
    ("override", "field", "allowed"),
    [
        ("laser.incidence_deg=95", "laser.incidence_deg = 95", "[0.0, 80.0]"),
        ("laser.wavelength_nm=-1", "laser.wavelength_nm = -1", "[200.0, 20000.0]"),
        ("wedge.angle_urad=0", "wedge.angle_urad = 0", "(0.0, 100000.0]"),
        ("wedge.glass.index=0.9", "wedge.glass.index = 0.9", "[1.0, 5.0]"),
        ("receiver.focal_length_mm=nan", "receiver.focal_length_mm = nan", "(0.0, 1000000.0]"),
        ("detector.width_px=2048.5", "detector.width_px = 2048.5", "integer in [8, 65536]"),
        ("detector.adc.bit_depth=32", "detector.adc.bit_depth = 32", "integer in [1, 24]"),
        ("noise.read.sigma_e=-2", "noise.read.sigma_e = -2", "[0.0, 1000000.0]"),
        ("ghosts.max_order=1", "ghosts.max_order = 1", "integer in [2, 20]"),
        ("sequence.frames=true", "sequence.frames = True", "integer in [1, 100000000]"),
        ("laser.signal_e='many'", "laser.signal_e = 'many'", "must be a number"),
    ],
)
def test_bad_value_names_field_value_and_range(override: str, field: str, allowed: str) -> None:
    with pytest.raises(SceneError) as info:
        load_scene(BASE, [override])
    message = str(info.value)
    assert field in message and allowed in message and "(from an override)" in message


def test_bad_value_in_file_is_reported_with_file_name(tmp_path: Path) -> None:
    text = BASE.read_text().replace("pitch_um = 5.5", "pitch_um = -5.5")
    (tmp_path / "bad.toml").write_text(text)
    with pytest.raises(SceneError, match=r"bad\.toml[\s\S]*detector\.pitch_um = -5\.5: must be in \(0\.0, 1000\.0\]"):
        load_scene(tmp_path / "bad.toml")


def test_unknown_table_lists_valid_tables() -> None:
    with pytest.raises(SceneError, match=r"unknown table\(s\) turbulence; valid tables: aberrations, ambient, "
                                         r"background, detector, ghosts, jitter, laser, noise, psf"):
        load_scene(BASE, ["turbulence.strength=1"])


def test_unknown_key_lists_valid_keys() -> None:
    with pytest.raises(SceneError, match=r"\[receiver\] unknown key\(s\) focal_mm; valid keys: aperture_mm, "
                                         r"axis_offset_x_urad"):
        load_scene(BASE, ["receiver.focal_mm=2578"])
    with pytest.raises(SceneError, match=r"\[noise\] unknown key\(s\) dark; valid keys: read, shot"):
        load_scene(BASE, ["noise.dark.rate_e=1"])


@pytest.mark.parametrize(
    ("override", "tags"),
    [
        ("wedge.glass.type=schott", "'index', 'sellmeier'"),
        ("aberrations.type=zernike", "'field_seidel', 'static'"),
        ("ambient.type=water", "'vacuum', 'air', 'index'"),
        ("psf.type=gaussian", "'physical', 'dimensionless'"),
        ("vibration.type=random", "'sinusoid', 'gaussian'"),
    ],
)
def test_unknown_type_lists_valid_types(override: str, tags: str) -> None:
    with pytest.raises(SceneError, match=re.escape(tags)):
        load_scene(BASE, [override])


def test_single_variant_type_is_checked() -> None:
    with pytest.raises(SceneError, match=r"noise\.shot\.type = 'gaussian'.*'poisson'"):
        load_scene(BASE, ["noise.shot.type=gaussian"])


def test_missing_required_table_and_field_are_named() -> None:
    data = tomllib.loads(BASE.read_text())
    del data["receiver"]
    del data["laser"]["wavelength_nm"]
    with pytest.raises(SceneError) as info:
        scene_from_dict(data)
    assert "receiver: required field is missing" in str(info.value)
    assert "laser.wavelength_nm: required field is missing" in str(info.value)


def test_overrides_parse_toml_values_and_switch_types() -> None:
    scene = load_scene(BASE, ["laser.incidence_deg=12.5", "laser.polarisation=p", "wedge.glass.type=sellmeier",
                              "ghosts.max_order=3", "aberrations.type=static", "aberrations.front_rad=[0,0,0,0,1]",
                              "aberrations.rear_rad=[0, 0, 0, 0, -1]"])
    assert scene.laser.incidence_deg == 12.5
    assert (scene.laser.polarisation.type, scene.laser.polarisation.angle_deg) == ("linear", 90.0)
    assert scene.wedge.glass.type == "sellmeier" and scene.wedge.glass.b[0] == 0.6961663
    assert scene.ghosts.max_order == 3 and scene.aberrations.rear_rad[4] == -1.0
    with pytest.raises(SceneError, match="must look like dotted.key=value"):
        load_scene(BASE, ["laser.incidence_deg"])
    with pytest.raises(SceneError, match="is a value, not a table"):
        load_scene(BASE, ["laser.incidence_deg.x=1"])


def test_scene_hash_follows_content_not_layout(tmp_path: Path) -> None:
    lines = BASE.read_text().splitlines()
    shuffled = tmp_path / "same.toml"
    # Same tables in another order, comments dropped: same resolved scene, same hash.
    blocks = "\n".join(lines).split("\n\n")
    shuffled.write_text("\n\n".join(reversed([b for b in blocks if not b.startswith("#")])) + "\n")
    base = load_scene(BASE)
    assert load_scene(shuffled).scene_hash == base.scene_hash
    assert load_scene(BASE, ["laser.incidence_deg=0.0"]).scene_hash == base.scene_hash
    assert load_scene(BASE, ["wedge.angle_urad=35.85"]).scene_hash != base.scene_hash


def test_noise_tables_map_onto_the_detector_pipeline() -> None:
    from simulator.detector.stages import DetectorNoise

    scene = load_scene(BASE)
    pipeline = DetectorNoise.from_tables(scene.detector_noise_tables())
    assert [s.name for s in pipeline.stages] == ["background", "shot", "full_well", "read", "gain", "adc"]
    assert pipeline.read.sigma_e == 5.0 and pipeline.gain.e_per_adu == 5.0 and pipeline.adc.bits == 12
    assert pipeline.full_well.capacity_e == 20000.0 and pipeline.background.level_e == 20.0
    bare = scene.model_copy(update={"noise": None, "background": None,
                                    "detector": scene.detector.model_copy(update={"adc": None})})
    assert bare.detector_noise_tables() == {}


def test_psf_sampling_physical_and_dimensionless() -> None:
    physical = load_scene(BASE, ["psf.type=physical"])
    p, w = physical.psf_sampling()
    assert p == pytest.approx(1064.4e-6 * 2578.0 / (600.0 * 5.5e-3), rel=1e-12)
    assert w == pytest.approx(10.0 / 300.0, rel=1e-12)
    # The Gaussian focal spot's 1/e^2 radius, 2 p / (pi w0/R), is ~16 px here (the data set issue's number).
    assert 2 * p / (math.pi * w) == pytest.approx(15.9, abs=0.1)
    assert load_scene(BASE).psf_sampling() == (1.5, 0.4)


def test_effect_tables_are_optional() -> None:
    data = tomllib.loads(BASE.read_text())
    for name in ("aberrations", "noise", "background", "jitter", "psf"):
        data.pop(name, None)
    data["detector"].pop("adc")
    scene = scene_from_dict(data)
    assert scene.aberrations is None and scene.noise is None and scene.jitter is None
    assert scene.detector.adc is None and scene.psf.type == "physical"
    assert "vibration" in EFFECT_TABLES
