"""The traced spot positions and spacing against exact float64 closed forms (tolerance 1e-4 px)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from simulator.geometry import trace
from simulator.scene import load_scene

SCENES = Path(__file__).resolve().parents[2] / "scenes"
WEDGES = {"wedge-49px": 35.84e-6, "wedge-115px": 83.94e-6}
INCIDENCES = (0.0, 1.0, 10.0, 30.0, 45.0)
TOL_PX = 1e-4


def closed_form_in_plane(n: float, n0: float, alpha: float, theta: float, order: int, axis_x: float, f_px: float,
                         cx: float, sign: float = 1.0) -> float:
    """x of the order-``order`` spot for an in-plane wedge, scalar angles only (oy = 0).

    Inside, the ray makes ``theta1`` with the front normal; each rear reflection subtracts
    ``2 alpha`` (``sign = -1`` for a wedge thicker towards -x); the exit angle follows from Snell.
    """
    theta1 = math.asin(n0 * math.sin(theta) / n)
    chi = theta1 - 2.0 * order * sign * alpha
    theta_out = theta if order == 0 else math.asin(n * math.sin(chi) / n0)
    return cx + f_px * math.tan((theta - theta_out) - axis_x)


def vector_reference(n: float, n0: float, alpha: float, psi: float, theta: float, order: int,
                     axis: tuple[float, float], f_px: float, centre: tuple[float, float]) -> tuple[float, float]:
    """(x, y) from plain float64 vector optics with the analytic normals (no Mitsuba)."""

    def unit(v):
        return v / np.linalg.norm(v)

    def refl(d, m):
        return d - 2 * np.dot(d, m) * m

    def refr(d, m, n1, n2):
        m = m if np.dot(d, m) < 0 else -m
        c = -np.dot(d, m)
        eta = n1 / n2
        return eta * d + (eta * c - math.sqrt(1 - eta**2 * (1 - c**2))) * m

    s, c = math.sin(theta), math.cos(theta)
    d = np.array([-s, 0.0, -c])
    front = np.array([0.0, 0.0, 1.0])
    rear = -np.array([math.sin(alpha) * math.cos(psi), math.sin(alpha) * math.sin(psi), math.cos(alpha)])
    if order == 0:
        d = refl(d, front)
    else:
        d = refr(d, front, n0, n)
        for k in range(order):
            d = refl(d, rear)
            d = refr(d, front, n, n0) if k == order - 1 else refl(d, front)
    r0, u0, v0 = np.array([-s, 0, c]), np.array([c, 0, s]), np.array([0.0, 1, 0])
    a = unit(r0 + math.tan(axis[0]) * u0 + math.tan(axis[1]) * v0)
    u = unit(u0 - np.dot(u0, a) * a)
    v = np.cross(a, u)
    return centre[0] + f_px * np.dot(d, u) / np.dot(d, a), centre[1] + f_px * np.dot(d, v) / np.dot(d, a)


@pytest.mark.parametrize("name", sorted(WEDGES))
@pytest.mark.parametrize("theta_deg", INCIDENCES)
def test_in_plane_positions_match_scalar_closed_form(name: str, theta_deg: float) -> None:
    scene = load_scene(SCENES / f"{name}.toml", {"laser.incidence_deg": theta_deg, "ghosts.max_order": 3,
                                                 "receiver.axis_offset_y_urad": 0.0, "wedge.diameter_mm": 150.0})
    result = trace(scene)
    f_px, cx = 2578.0 / 5.5e-3, 1023.5
    ox = scene.receiver.axis_offset_x_urad * 1e-6
    for spot in result.spots:
        x = closed_form_in_plane(1.458464, 1.0, WEDGES[name], math.radians(theta_deg), spot.order, ox, f_px, cx)
        assert spot.x_px == pytest.approx(x, abs=TOL_PX)
        assert spot.y_px == pytest.approx(1023.5, abs=TOL_PX)
    assert [s.path for s in result.spots] == ["front", "rear", "ghost2", "ghost3"]
    exact = abs(closed_form_in_plane(1.458464, 1.0, WEDGES[name], math.radians(theta_deg), 1, ox, f_px, cx)
                - closed_form_in_plane(1.458464, 1.0, WEDGES[name], math.radians(theta_deg), 0, ox, f_px, cx))
    assert result.spacing_px == pytest.approx(exact, abs=TOL_PX)


@pytest.mark.parametrize("name", sorted(WEDGES))
@pytest.mark.parametrize("theta_deg", (0.0, 20.0, 45.0))
@pytest.mark.parametrize("psi_deg", (90.0, 180.0, 237.0))
@pytest.mark.parametrize("ambient", ("vacuum", "air"))
def test_any_orientation_matches_vector_reference(name, theta_deg, psi_deg, ambient) -> None:
    scene = load_scene(SCENES / f"{name}.toml", {"laser.incidence_deg": theta_deg, "wedge.tilt_azimuth_deg": psi_deg,
                                                 "ghosts.max_order": 3, "ambient.type": ambient,
                                                 "wedge.diameter_mm": 150.0})
    result = trace(scene)
    n0 = 1.0 if ambient == "vacuum" else 1.000277
    axis = (scene.receiver.axis_offset_x_urad * 1e-6, scene.receiver.axis_offset_y_urad * 1e-6)
    for spot in result.spots:
        x, y = vector_reference(1.458464, n0, WEDGES[name], math.radians(psi_deg), math.radians(theta_deg),
                                spot.order, axis, 2578.0 / 5.5e-3, (1023.5, 1023.5))
        assert (spot.x_px, spot.y_px) == pytest.approx((x, y), abs=TOL_PX)
    assert result.ambient_index == n0


@pytest.mark.parametrize(("name", "expected"), [("wedge-49px", 49.002), ("wedge-115px", 114.766)])
def test_normal_incidence_spacing_is_2n_alpha_f_over_pitch(name: str, expected: float) -> None:
    scene = load_scene(SCENES / f"{name}.toml")
    small_angle = 2 * 1.458464 * WEDGES[name] * 2578.0 / 5.5e-3
    # Off-axis projection (axis offsets of ~1 mrad) changes the spacing by ~1e-6 relative.
    assert trace(scene).spacing_px == pytest.approx(small_angle, rel=1e-5)
    assert small_angle == pytest.approx(expected, abs=5e-4)


@pytest.mark.parametrize(("name", "expected"), [("wedge-49px", 48.71), ("wedge-115px", 114.07)])
def test_malitson_sellmeier_index_and_spacing(name: str, expected: float) -> None:
    result = trace(load_scene(SCENES / f"{name}.toml", ["wedge.glass.type=sellmeier"]))
    assert result.glass_index == pytest.approx(1.4496, abs=5e-5)
    assert result.spacing_px == pytest.approx(expected, abs=0.01)


def test_air_ambient_shrinks_49px_spacing_by_its_index() -> None:
    vacuum = trace(load_scene(SCENES / "wedge-49px.toml")).spacing_px
    air = trace(load_scene(SCENES / "wedge-49px.toml", ["ambient.type=air"])).spacing_px
    assert vacuum - air == pytest.approx(vacuum * (1 - 1 / 1.000277), rel=1e-3)
    assert vacuum - air == pytest.approx(0.0136, abs=2e-4)


def test_spacing_changes_at_first_order_with_incidence() -> None:
    """In-plane: spacing ~ cos(theta_t)/cos(theta) x normal; out of plane: ~ cos(theta_t) (to 1e-3)."""
    base = trace(load_scene(SCENES / "wedge-49px.toml")).spacing_px
    theta = math.radians(30.0)
    cos_t = math.sqrt(1 - (math.sin(theta) / 1.458464) ** 2)
    in_plane = trace(load_scene(SCENES / "wedge-49px.toml", ["laser.incidence_deg=30"])).spacing_px
    out_plane = trace(load_scene(SCENES / "wedge-49px.toml", ["laser.incidence_deg=30",
                                                              "wedge.tilt_azimuth_deg=90"])).spacing_px
    assert in_plane / base == pytest.approx(cos_t / math.cos(theta), rel=1e-3)
    assert out_plane / base == pytest.approx(cos_t, rel=1e-3)


def test_beam_tilt_moves_both_spots_together() -> None:
    """+x tilt of 2 urad moves every spot by f tan(2 urad) / pitch = 0.9375 px towards +x (to 1e-4 px)."""
    scene = load_scene(SCENES / "wedge-49px.toml", ["receiver.axis_offset_y_urad=0", "receiver.axis_offset_x_urad=0"])
    still, tilted = trace(scene), trace(scene, beam_tilt=(2e-6, 0.0))
    for a, b in zip(still.spots, tilted.spots):
        assert b.x_px - a.x_px == pytest.approx(2578.0 / 5.5e-3 * math.tan(2e-6), abs=1e-4)
        assert b.y_px == pytest.approx(a.y_px, abs=1e-9)
    assert tilted.spacing_px == pytest.approx(still.spacing_px, abs=1e-4)


def test_wedge_tilt_turns_front_reflection_by_twice_the_tilt() -> None:
    scene = load_scene(SCENES / "wedge-49px.toml", ["receiver.axis_offset_y_urad=0", "receiver.axis_offset_x_urad=0"])
    still, tilted = trace(scene), trace(scene, wedge_tilt=(0.0, 1e-6))
    shift = tilted.spot("front").y_px - still.spot("front").y_px
    assert shift == pytest.approx(2578.0 / 5.5e-3 * math.tan(2e-6), abs=1e-4)


def test_ghost_walking_off_the_face_is_vignetted() -> None:
    """At 45 deg a 10 mm wedge walks the beam ~11 mm per internal round trip: ghost3 leaves a 50.8 mm face."""
    overrides = {"laser.incidence_deg": 45.0, "ghosts.max_order": 3}
    small = trace(load_scene(SCENES / "wedge-49px.toml", overrides))
    large = trace(load_scene(SCENES / "wedge-49px.toml", {**overrides, "wedge.diameter_mm": 150.0}))
    assert [s.path for s in small.spots] == ["front", "rear", "ghost2"]
    assert [s.path for s in large.spots] == ["front", "rear", "ghost2", "ghost3"]


def test_main_spot_missing_the_receiver_is_an_error() -> None:
    scene = load_scene(SCENES / "wedge-49px.toml", ["receiver.axis_offset_x_urad=150000"])
    with pytest.raises(ValueError, match="misses the wedge or the receiver aperture"):
        trace(scene)


def test_jitter_sweep_never_loses_a_spot_and_moves_linearly() -> None:
    """Beams through any point of a face hit it: 401 tilts (one once aimed a fan apex) all trace, to 1e-4 px."""
    scene = load_scene(SCENES / "wedge-49px.toml")
    still = trace(scene)
    f_px = 2578.0 / 5.5e-3
    for i in range(-200, 201):
        tilt = i * 1e-8
        moved = trace(scene, beam_tilt=(tilt, -tilt))
        assert moved.spot("front").x_px - still.spot("front").x_px == pytest.approx(f_px * math.tan(tilt), abs=1e-4)
        assert moved.spacing_px == pytest.approx(still.spacing_px, abs=1e-4)
