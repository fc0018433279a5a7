"""Spot detection on full frames: accuracy against the trace, ghosts, empty frames, edges, merges, saturation."""
from __future__ import annotations

import numpy as np
import pytest
from detection_frames import SCENES, scene_frame, simple_frame

from simulator.detection import DetectionParams, detect_spots, params_from_scene
from simulator.geometry import trace
from simulator.scene import load_scene

#: A coarse position must lie within this distance (px) of the traced paraxial point. The bench's coma
#: (S2 ~ 1 rad) alone moves the centre of gravity by ~0.13 px; noise adds ~0.01 px.
COARSE_TOLERANCE_PX = 0.5
#: Beam tilt (rad) so the frame's spots are away from the zero-tilt layout the detector was given.
TILT = (3e-6, -2e-6)


def _distance(spot, traced) -> float:
    return float(np.hypot(spot.x_px - traced.x_px, spot.y_px - traced.y_px))


@pytest.mark.parametrize("name", ["wedge-49px", "wedge-115px"])
def test_main_spots_within_half_pixel_of_trace_on_noisy_adu_frame(name):
    scene = load_scene(SCENES / f"{name}.toml")
    traced = trace(scene, beam_tilt=TILT)
    frame = scene_frame(scene, traced.spots, np.random.default_rng(11))
    detection = detect_spots(frame, scene)
    assert [s.label for s in detection.spots] == ["main", "main"]
    assert detection.has_pair
    for path in ("front", "rear"):
        spot = detection.spot(path)
        assert _distance(spot, traced.spot(path)) < COARSE_TOLERANCE_PX
        assert not (spot.edge_clipped or spot.merged or spot.saturated or spot.neighbour_in_window)
    spacing = np.hypot(*(detection.positions[0] - detection.positions[1]))
    assert abs(spacing - traced.spacing_px) < COARSE_TOLERANCE_PX


def test_ghosts_are_labelled_ghost_never_main():
    # A brighter laser makes ghost2 (1.1e-3 of a main spot) detectable; frames in e- without a full well.
    scene = load_scene(SCENES / "wedge-49px.toml", {"ghosts.max_order": 3, "laser.signal_e": 5e7})
    traced = trace(scene, beam_tilt=TILT)
    frame = scene_frame(scene, traced.spots, np.random.default_rng(12), stages=("background", "shot", "read"))
    detection = detect_spots(frame, scene)
    assert sorted(s.path for s in detection.main) == ["front", "rear"]
    assert all(s.path in ("front", "rear") for s in detection.main)
    ghost = detection.spot("ghost2")
    assert ghost.label == "ghost"
    assert _distance(ghost, traced.spot("ghost2")) < COARSE_TOLERANCE_PX
    assert all(s.label == "ghost" for s in detection.spots if s.path is None or s.path.startswith("ghost"))


def test_ghost_brighter_than_noise_is_never_main_even_alone():
    # Only the ghost and one main spot in the frame: the flux cut still calls the faint one a ghost.
    scene = load_scene(SCENES / "wedge-49px.toml", {"ghosts.max_order": 2, "laser.signal_e": 5e7})
    traced = trace(scene)
    spots = [traced.spot("front"), traced.spot("ghost2")]
    frame = scene_frame(scene, spots, np.random.default_rng(13), stages=("background", "shot", "read"))
    detection = detect_spots(frame, scene)
    assert [(s.label, s.path) for s in detection.spots] == [("main", "front"), ("ghost", "ghost2")]


def test_noise_only_and_constant_frames_give_empty_detection():
    scene = load_scene(SCENES / "wedge-49px.toml")
    params = params_from_scene(scene)
    noise = scene_frame(scene, [], np.random.default_rng(14))
    assert len(detect_spots(noise, params)) == 0
    for constant in (np.zeros((2048, 2048), np.float32), np.full((300, 200), 7.0)):
        detection = detect_spots(constant, DetectionParams())
        assert detection.spots == () and detection.positions.shape == (0, 2)
        windows, origins = detection.windows(constant)
        assert windows.shape == (0, 32, 32) and origins.shape == (0, 2)


def test_single_main_spot_takes_the_nearer_traced_path():
    scene = load_scene(SCENES / "wedge-115px.toml")
    traced = trace(scene, beam_tilt=TILT)
    frame = scene_frame(scene, [traced.spot("rear")], np.random.default_rng(15))
    detection = detect_spots(frame, scene)
    assert [(s.label, s.path) for s in detection.spots] == [("main", "rear")]
    assert not detection.has_pair


def test_spot_near_the_edge_keeps_its_window_inside_and_is_flagged():
    rng = np.random.default_rng(16)
    xy = np.array([[3.3, 200.6], [250.2, 508.9], [120.4, 130.7]])
    frame = simple_frame((512, 300), xy, 7e4, rng)
    detection = detect_spots(frame, DetectionParams(smoothing_sigma_px=0.95), window=32)
    assert len(detection) == 3
    for spot in detection.spots:
        truth = xy[np.argmin(np.hypot(*(xy - [spot.x_px, spot.y_px]).T))]
        assert np.hypot(spot.x_px - truth[0], spot.y_px - truth[1]) < COARSE_TOLERANCE_PX
        ox, oy = spot.window_origin
        assert 0 <= ox <= 300 - 32 and 0 <= oy <= 512 - 32
        near_edge = truth[0] < 16 or truth[1] > 512 - 17
        assert spot.edge_clipped == near_edge
    windows, origins = detection.windows(frame)
    assert windows.shape == (3, 32, 32)
    np.testing.assert_array_equal(origins, detection.origins)


def test_spots_too_close_are_reported_merged():
    rng = np.random.default_rng(17)
    seidel = [1.0, 1.0, 0.13, 0.26, 0.02]
    params = DetectionParams(smoothing_sigma_px=0.95)
    merged = detect_spots(simple_frame((256, 256), [[100.3, 120.2], [105.3, 120.2]], 7e4, rng, seidel=seidel), params)
    assert len(merged) == 1 and merged.spots[0].merged
    assert not merged.has_pair
    apart = detect_spots(simple_frame((256, 256), [[100.3, 120.2], [140.3, 120.2]], 7e4, rng, seidel=seidel), params)
    assert len(apart) == 2 and not any(s.merged for s in apart.spots)


def test_saturated_spots_are_flagged_and_still_found():
    # Ten times the bench's power: the spot peaks pass the 12-bit ADC's top code.
    scene = load_scene(SCENES / "wedge-49px.toml", {"laser.signal_e": 2e7})
    traced = trace(scene)
    frame = scene_frame(scene, traced.spots, np.random.default_rng(18))
    detection = detect_spots(frame, scene)
    assert sorted(s.path for s in detection.main) == ["front", "rear"]
    for spot in detection.main:
        assert spot.saturated and spot.peak == 4095.0
        assert _distance(spot, traced.spot(spot.path)) < COARSE_TOLERANCE_PX


def test_front_and_rear_follow_the_layout_not_the_flux():
    # The rear spot made brighter than the front one keeps its path: assignment is by geometry.
    scene = load_scene(SCENES / "wedge-49px.toml")
    traced = trace(scene)
    front, rear = traced.spot("front"), traced.spot("rear")
    frame = simple_frame((2048, 2048), [[front.x_px, front.y_px], [rear.x_px, rear.y_px]], np.array([5e4, 9e4]),
                         np.random.default_rng(19))
    detection = detect_spots(frame, params_from_scene(scene, unit="e"))
    assert [s.path for s in detection.spots] == ["rear", "front"]


def test_nan_frame_raises_value_error_naming_frame():
    frame = np.zeros((64, 64))
    frame[5, 7] = np.nan
    with pytest.raises(ValueError, match=r"frame.*\(x=7, y=5\)"):
        detect_spots(frame)
    with pytest.raises(ValueError, match="frame"):
        detect_spots(np.zeros((4, 64, 64)))
    with pytest.raises(ValueError, match="window"):
        detect_spots(np.zeros((16, 64)), window=32)


def test_detection_params_reject_out_of_range_values():
    with pytest.raises(ValueError, match="k_sigma"):
        DetectionParams(k_sigma=0.0)
    with pytest.raises(ValueError, match="min_area_px"):
        DetectionParams(min_area_px=0)
    with pytest.raises(ValueError, match="scene_or_params"):
        detect_spots(np.zeros((64, 64)), "wedge-49px")
