"""Local Seidel vectors from the field-dependent model and from static per-spot vectors."""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from simulator.geometry import trace
from simulator.geometry.seidel import field_seidel_vector
from simulator.scene import load_scene

SCENES = Path(__file__).resolve().parents[2] / "scenes"


def test_field_seidel_gives_each_spot_its_own_vector() -> None:
    scene = load_scene(SCENES / "wedge-115px.toml")
    result = trace(scene)
    front, rear = result.spot("front"), result.spot("rear")
    ab = scene.aberrations
    half_diagonal_mm = 0.5 * 5.5e-3 * math.hypot(2048, 2048)
    for spot in (front, rear):
        h = math.hypot(spot.x_px - 1023.5, spot.y_px - 1023.5) * 5.5e-3 / half_diagonal_mm
        assert spot.field_height == pytest.approx(h, rel=1e-12)
        assert spot.field_azimuth_rad == pytest.approx(math.atan2(spot.y_px - 1023.5, spot.x_px - 1023.5), abs=1e-12)
        assert spot.seidel_azimuth_rad == spot.field_azimuth_rad
        expected = (ab.w040_rad, ab.w131_rad * h, ab.w222_rad * h**2 / 2, (ab.w220_rad + ab.w222_rad / 2) * h**2,
                    ab.w311_rad * h**3)
        assert spot.seidel_rad == pytest.approx(expected, rel=1e-12)
    # The two spots sit at different field points: coma differs by W131 * (h_rear - h_front).
    assert abs(rear.field_height - front.field_height) > 0.02
    assert abs(rear.seidel_rad[1] - front.seidel_rad[1]) == pytest.approx(
        ab.w131_rad * abs(rear.field_height - front.field_height), rel=1e-12)
    assert front.seidel_rad[0] == rear.seidel_rad[0]


def test_astigmatism_splits_into_cos2t_and_defocus() -> None:
    """W222 rho^2 cos^2 t = W222/2 rho^2 cos 2t + W222/2 rho^2, checked at t = 0 and t = pi/2."""
    scene = load_scene(SCENES / "wedge-49px.toml", ["aberrations.w220_rad=0", "aberrations.w222_rad=2.0"])
    s = field_seidel_vector(scene.aberrations, 0.7)
    for t, cos2 in ((0.0, 1.0), (math.pi / 2, 0.0)):
        assert s[2] * math.cos(2 * t) + s[3] == pytest.approx(2.0 * 0.49 * cos2, abs=1e-15)


def test_static_vectors_are_used_per_spot_in_the_detector_frame() -> None:
    overrides = {"aberrations.type": "static", "aberrations.front_rad": [1, 2, 3, 4, 5],
                 "aberrations.rear_rad": [0.5, -1, 0, 0, 2], "ghosts.max_order": 3}
    result = trace(load_scene(SCENES / "wedge-49px.toml", overrides))
    assert result.spot("front").seidel_rad == (1.0, 2.0, 3.0, 4.0, 5.0)
    assert result.spot("rear").seidel_rad == (0.5, -1.0, 0.0, 0.0, 2.0)
    assert result.spot("ghost2").seidel_rad == (0.5, -1.0, 0.0, 0.0, 2.0)
    assert all(s.seidel_azimuth_rad == 0.0 for s in result.spots)
    with_ghost = trace(load_scene(SCENES / "wedge-49px.toml", {**overrides, "aberrations.ghost_rad": [0, 0, 0, 1, 0]}))
    assert with_ghost.spot("ghost3").seidel_rad == (0.0, 0.0, 0.0, 1.0, 0.0)


def test_no_aberrations_table_gives_zero_vectors() -> None:
    data_free = load_scene(SCENES / "wedge-49px.toml")
    scene = data_free.model_copy(update={"aberrations": None})
    assert all(s.seidel_rad == (0.0,) * 5 for s in trace(scene).spots)
