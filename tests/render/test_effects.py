"""Each effect is opt-in: off it changes no pixel, on it changes what it should."""
from __future__ import annotations

import numpy as np
import pytest
from render_helpers import SCENE_49, quiet_scene, small_scene
from stat_checks import check_mean, check_sd, check_variance

from simulator.render import FrameRenderer

F_PX_PER_RAD = 2578.0 / 5.5e-3  # focal length over pitch, px per radian of beam tilt


def _expected(renderer: FrameRenderer, index: int) -> np.ndarray:
    streams = renderer.streams(index)
    windows = renderer.spot_windows(renderer.trace(renderer.tilts(index, streams)))
    return renderer.expected_frame(windows)[0]


def test_without_detector_tables_the_frame_is_the_expected_image() -> None:
    renderer = FrameRenderer(quiet_scene())
    image, truth = renderer(0)
    assert renderer.noise.stages == () and truth["unit"] == "e-"
    assert np.array_equal(image, _expected(renderer, 0).astype(np.float32))
    # Nothing outside the windows: the rest of the frame is exactly 0.
    lit = np.zeros(image.shape, bool)
    for spot in truth["spots"]:
        x0, y0 = spot["window_origin_px"]
        lit[max(y0, 0):y0 + 32, max(x0, 0):x0 + 32] = True
    assert np.all(image[~lit] == 0.0) and image[lit].sum() > 0


def test_background_adds_its_level_exactly() -> None:
    quiet = FrameRenderer(quiet_scene())
    lifted = FrameRenderer(quiet_scene(overrides=["background.level_e=37.5"]))
    a, b = quiet(2)[0].astype(np.float64), lifted(2)[0].astype(np.float64)
    # float32 rounding of (expected + 37.5) vs expected: within half an ulp of the larger value.
    assert np.allclose(b - a, 37.5, rtol=0, atol=np.spacing(np.float32(b.max())))
    assert (b - a).mean() == pytest.approx(37.5, abs=1e-6)


def test_background_with_shot_noise_raises_the_mean_by_the_level() -> None:
    renderer = FrameRenderer(quiet_scene(overrides=["background.level_e=20.0", "noise.shot.type=poisson"]))
    image, truth = renderer(1)
    far = image[:, 200:]  # no spot window reaches x >= 200 on this small frame
    assert truth["spots"][1]["window_origin_px"][0] + 32 < 200
    # Poisson(20) pixels: mean and variance 20, fourth central moment 20 + 3 20^2 (false-failure 1e-6 each)
    check_mean(far.reshape(-1), 20.0, sd=np.sqrt(20.0), p_false=1e-6)
    check_variance(far.reshape(-1), 20.0, 20.0 + 3 * 20.0**2, p_false=1e-6)


def test_read_noise_has_its_variance_and_no_mean() -> None:
    renderer = FrameRenderer(quiet_scene(overrides=["noise.read.sigma_e=4.0"]))
    image = renderer(0)[0].astype(np.float64) - _expected(renderer, 0)
    # N(0, 4^2) pixels: mean zero and sd 4 (false-failure 1e-6 each)
    check_mean(image.reshape(-1), 0.0, sd=4.0, p_false=1e-6)
    check_sd(image.reshape(-1), 4.0, p_false=1e-6)


def test_adc_gives_integer_codes_in_range() -> None:
    image, truth = FrameRenderer(small_scene())(0)
    assert truth["unit"] == "ADU"
    assert np.all(image == np.round(image)) and image.min() >= 0 and image.max() <= 4095
    # Bias 100 ADU plus 20 e- background at 5 e-/ADU.
    assert float(np.median(image)) == pytest.approx(104.0, abs=1.0)


@pytest.mark.parametrize("zero_effect", [
    ["jitter.sigma_x_urad=0", "jitter.sigma_y_urad=0"],
    ["vibration.type=sinusoid", "vibration.frequency_hz=3.0"],
    ["vibration.type=gaussian", "vibration.target=receiver"],
    ["ghosts.max_order=3", "ghosts.min_relative_power=0.5"],
    ["noise.read.sigma_e=0"],
])
def test_declared_effect_at_zero_changes_no_pixel(zero_effect: list[str]) -> None:
    """A declared effect of zero size gives the frame of the scene without it, bit for bit (the other
    effects, shot noise and ADC included, stay on: each effect draws from its own stream)."""
    removed = ("jitter", "noise.read")
    base = FrameRenderer(small_scene(SCENE_49, removed))
    other = FrameRenderer(small_scene(SCENE_49, removed, zero_effect))
    assert base.noise.shot is not None and base.noise.adc is not None
    a, ta = base(4)
    b, tb = other(4)
    assert np.array_equal(a, b)
    assert [s["position_px"] for s in ta["spots"]] == [s["position_px"] for s in tb["spots"]]


def test_jitter_moves_both_spots_together_and_keeps_the_spacing() -> None:
    still = FrameRenderer(quiet_scene())(3)[1]
    moved = FrameRenderer(quiet_scene(overrides=["jitter.sigma_x_urad=3", "jitter.sigma_y_urad=2"]))(3)[1]
    tx, ty = moved["beam_tilt_rad"]
    assert abs(tx) > 1e-7 and abs(ty) > 1e-7
    for a, b in zip(still["spots"], moved["spots"]):
        dx = b["position_px"][0] - a["position_px"][0]
        dy = b["position_px"][1] - a["position_px"][1]
        assert dx == pytest.approx(F_PX_PER_RAD * tx, rel=1e-6)
        assert dy == pytest.approx(F_PX_PER_RAD * ty, rel=1e-6)
    assert moved["spacing_px"] == pytest.approx(still["spacing_px"], abs=1e-6)
    # And the pixels follow the spots: the window origins shift with them when the move exceeds 1 px.
    assert moved["spots"][0]["window_origin_px"] != still["spots"][0]["window_origin_px"] or abs(
        F_PX_PER_RAD * tx) < 1


def test_drift_is_rate_times_time() -> None:
    renderer = FrameRenderer(quiet_scene(overrides=["jitter.drift_x_urad_per_s=0.9",
                                                    "jitter.drift_y_urad_per_s=-0.45"]))
    for index in (0, 5, 90):
        truth = renderer(index)[1]
        t = index / 9.0
        assert truth["time_s"] == t
        assert truth["beam_tilt_rad"] == [0.9 * t * 1e-6, -0.45 * t * 1e-6]


def test_sinusoidal_wedge_vibration_follows_its_formula_and_moves_the_spots() -> None:
    over = ["vibration.type=sinusoid", "vibration.amplitude_x_urad=2.0", "vibration.amplitude_y_urad=1.0",
            "vibration.frequency_hz=1.3", "vibration.phase_deg=30"]
    renderer = FrameRenderer(quiet_scene(overrides=over))
    still = FrameRenderer(quiet_scene())(7)[1]
    truth = renderer(7)[1]
    s = np.sin(2 * np.pi * 1.3 * 7 / 9.0 + np.radians(30.0))
    assert truth["wedge_tilt_rad"] == pytest.approx([2e-6 * s, 1e-6 * s], rel=1e-12)
    # A wedge tilt turns the reflections by twice the tilt.
    dx = truth["spots"][0]["position_px"][0] - still["spots"][0]["position_px"][0]
    assert dx == pytest.approx(2 * F_PX_PER_RAD * 2e-6 * s, rel=1e-3)


def test_ghosts_add_spots_to_the_truth_and_their_light_to_the_frame() -> None:
    plain = FrameRenderer(quiet_scene())
    ghosted = FrameRenderer(quiet_scene(overrides=["ghosts.max_order=2"]))
    a, ta = plain(0)
    b, tb = ghosted(0)
    assert [s["path"] for s in ta["spots"]] == ["front", "rear"]
    assert [s["path"] for s in tb["spots"]] == ["front", "rear", "ghost2"]
    ghost = tb["spots"][2]
    x0, y0 = ghost["window_origin_px"]
    extra = b.astype(np.float64) - a.astype(np.float64)
    assert extra[y0:y0 + 32, x0:x0 + 32].sum() == pytest.approx(ghost["power"] * ghost["energy_in_window"],
                                                                rel=1e-5)
    extra[y0:y0 + 32, x0:x0 + 32] = 0.0
    assert np.all(extra == 0.0)


def test_stop_changes_the_spots_only_slightly_for_the_untruncated_beam() -> None:
    """w0/R = 0.4: the rim carries 4e-6 of the peak intensity, so a hard stop is nearly invisible."""
    a = FrameRenderer(quiet_scene())(0)[0].astype(np.float64)
    b = FrameRenderer(quiet_scene(overrides=["stop.type=circular"]))(0)[0].astype(np.float64)
    assert not np.array_equal(a, b)
    assert np.abs(b - a).max() < 1e-3 * a.max()
    assert b.sum() == pytest.approx(a.sum(), rel=1e-4)
