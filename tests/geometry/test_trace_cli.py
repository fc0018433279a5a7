"""``doublespot trace``: JSON at full float64 precision, overrides validated, XML export."""
from __future__ import annotations

import json
from pathlib import Path

from simulator.cli import main
from simulator.geometry import trace
from simulator.scene import load_scene

SCENES = Path(__file__).resolve().parents[2] / "scenes"


def test_trace_json_round_trips_the_float64_positions(capsys) -> None:
    scene_path = str(SCENES / "wedge-115px.toml")
    assert main(["trace", scene_path, "--json", "--set", "laser.incidence_deg=30", "--set", "ghosts.max_order=2"]) == 0
    out = json.loads(capsys.readouterr().out)
    expected = trace(load_scene(scene_path, ["laser.incidence_deg=30", "ghosts.max_order=2"]))
    assert [s["path"] for s in out["spots"]] == ["front", "rear", "ghost2"]
    for row, spot in zip(out["spots"], expected.spots):
        assert (row["x_px"], row["y_px"]) == (spot.x_px, spot.y_px)  # bit-identical after the JSON round trip
        assert row["relative_power"] == spot.relative_power and tuple(row["seidel_rad"]) == spot.seidel_rad
        assert {"field_height", "field_azimuth_rad", "seidel_azimuth_rad"} <= set(row)
    assert out["spacing_px"] == expected.spacing_px
    assert (out["glass_index"], out["ambient_index"]) == (1.458464, 1.0)
    assert out["scene_hash"] == load_scene(scene_path, ["laser.incidence_deg=30", "ghosts.max_order=2"]).scene_hash


def test_trace_rejects_a_bad_override_with_its_range(capsys) -> None:
    assert main(["trace", str(SCENES / "wedge-49px.toml"), "--set", "wedge.angle_urad=-3"]) == 2
    err = capsys.readouterr().err
    assert "wedge.angle_urad = -3 (from an override): must be in (0.0, 100000.0]" in err


def test_trace_text_output_and_xml(tmp_path: Path, capsys) -> None:
    xml = tmp_path / "bench.xml"
    assert main(["trace", str(SCENES / "wedge-49px.toml"), "--xml", str(xml), "--beam-tilt-urad", "1", "0"]) == 0
    text = capsys.readouterr().out
    assert "spacing of front and rear spots: 49.00" in text and "ambient index 1.0" in text
    assert xml.exists() and (tmp_path / "bench-rear.ply").exists()
