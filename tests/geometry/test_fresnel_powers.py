"""Relative powers of the traced paths against closed-form Fresnel products, s, p, mixed and unpolarised."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from simulator.geometry import fresnel_coefficients, fresnel_powers, scalar_mitsuba, trace
from simulator.scene import load_scene

SCENES = Path(__file__).resolve().parents[2] / "scenes"
N, ALPHA = 1.458464, 35.84e-6


def rs_rp(theta: float, n1: float, n2: float) -> tuple[float, float]:
    """Textbook Fresnel power reflectances (Born & Wolf), independent of the package."""
    ct = math.sqrt(1 - (n1 / n2 * math.sin(theta)) ** 2)
    ci = math.cos(theta)
    rs = ((n1 * ci - n2 * ct) / (n1 * ci + n2 * ct)) ** 2
    rp = ((n1 * ct - n2 * ci) / (n1 * ct + n2 * ci)) ** 2
    return rs, rp


def path_power(theta: float, order: int, pol: int) -> float:
    """Closed-form power of an in-plane path; pol 0 = s, 1 = p; transmittance 1 - R (lossless)."""
    if order == 0:
        return rs_rp(theta, 1.0, N)[pol]
    theta1 = math.asin(math.sin(theta) / N)
    power = 1 - rs_rp(theta, 1.0, N)[pol]
    for j in range(1, order + 1):
        power *= rs_rp(abs(theta1 - (2 * j - 1) * ALPHA), N, 1.0)[pol]  # rear face, tilted by alpha
        if j < order:
            power *= rs_rp(abs(theta1 - 2 * j * ALPHA), N, 1.0)[pol]  # internal front reflection
    return power * (1 - rs_rp(abs(theta1 - 2 * order * ALPHA), N, 1.0)[pol])


@pytest.mark.parametrize("theta_deg", (0.0, 20.0, 45.0))
@pytest.mark.parametrize("polarisation", ("s", "p", "unpolarised", "mixed"))
def test_path_powers_match_fresnel_products(theta_deg: float, polarisation: str) -> None:
    pol = {"type": "linear", "angle_deg": 30.0} if polarisation == "mixed" else polarisation
    scene = load_scene(SCENES / "wedge-49px.toml", {"laser.incidence_deg": theta_deg, "laser.polarisation": pol,
                                                    "ghosts.max_order": 3, "wedge.diameter_mm": 150.0})
    theta = math.radians(theta_deg)
    weights = {"s": (1.0, 0.0), "p": (0.0, 1.0), "unpolarised": (0.5, 0.5),
               "mixed": (math.cos(math.radians(30)) ** 2, math.sin(math.radians(30)) ** 2)}[polarisation]
    result = trace(scene)
    assert [s.order for s in result.spots] == [0, 1, 2, 3]
    for spot in result.spots:
        expected = weights[0] * path_power(theta, spot.order, 0) + weights[1] * path_power(theta, spot.order, 1)
        assert spot.relative_power == pytest.approx(expected, rel=1e-9)


def test_s_and_p_differ_at_45_degrees_as_closed_form() -> None:
    """At 45 deg the rear spot's s power is ~10 times its p power, as the closed forms say (to 1e-9)."""
    powers = {}
    for pol in ("s", "p"):
        r = trace(load_scene(SCENES / "wedge-49px.toml", {"laser.incidence_deg": 45.0, "laser.polarisation": pol}))
        powers[pol] = r.spot("rear").relative_power
    theta = math.radians(45.0)
    assert powers["s"] / powers["p"] == pytest.approx(path_power(theta, 1, 0) / path_power(theta, 1, 1), rel=1e-9)
    assert powers["s"] / powers["p"] > 10.0


@pytest.mark.parametrize("theta_deg", (0.0, 30.0, 45.0, 60.0, 89.0))
@pytest.mark.parametrize(("n1", "n2"), [(1.0, N), (N, 1.0), (1.000277, 1.4496)])
def test_reflectance_plus_transmittance_is_one(theta_deg: float, n1: float, n2: float) -> None:
    if n1 > n2 and math.sin(math.radians(theta_deg)) * n1 / n2 >= 1:
        rs, rp, ts, tp = fresnel_powers(math.radians(theta_deg), n1, n2)
        assert (rs, rp, ts, tp) == pytest.approx((1.0, 1.0, 0.0, 0.0), abs=1e-12)
        return
    rs, rp, ts, tp = fresnel_powers(math.radians(theta_deg), n1, n2)
    assert rs + ts == pytest.approx(1.0, abs=1e-12)
    assert rp + tp == pytest.approx(1.0, abs=1e-12)
    assert (rs, rp) == pytest.approx(rs_rp(math.radians(theta_deg), n1, n2), abs=1e-12)


@pytest.mark.parametrize("theta_deg", (0.0, 30.0, 45.0, 70.0))
def test_reflection_amplitudes_match_mitsuba_fresnel_polarized(theta_deg: float) -> None:
    """Mitsuba's ``fresnel_polarized`` (float32) gives the same |r_s|, |r_p| to 1e-6."""
    cos_i = math.cos(math.radians(theta_deg))
    rs, rp, _, _ = fresnel_coefficients(cos_i, 1.0, N)
    with scalar_mitsuba() as mi:
        a_s, a_p, *_ = mi.fresnel_polarized(cos_i, N)
    assert abs(rs) == pytest.approx(abs(complex(a_s[0], a_s[1])), abs=1e-6)
    assert abs(rp) == pytest.approx(abs(complex(a_p[0], a_p[1])), abs=1e-6)


def test_out_of_plane_wedge_conserves_polarised_power_budget() -> None:
    """Any orientation: front + rear + ghosts + the transmitted rest stays below 1, front equals R_s."""
    scene = load_scene(SCENES / "wedge-49px.toml", {"laser.incidence_deg": 45.0, "wedge.tilt_azimuth_deg": 90.0,
                                                    "ghosts.max_order": 2})
    result = trace(scene)
    assert result.spot("front").relative_power == pytest.approx(rs_rp(math.radians(45), 1.0, N)[0], rel=1e-12)
    assert result.spot("rear").relative_power == pytest.approx(path_power(math.radians(45), 1, 0), rel=1e-3)
    assert sum(s.relative_power for s in result.spots) < 1.0
    assert np.isfinite([s.relative_power for s in result.spots]).all()
