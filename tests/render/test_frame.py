"""Frame composition: by-hand pipeline equality, light conservation at placement, determinism, truth."""
from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
from render_helpers import SCENE_49, SCENES, quiet_scene, small_scene

from simulator.campaign import frame_rng, run_campaign
from simulator.detector import Adc, Background, DetectorNoise, FullWell, Gain, ReadNoise
from simulator.geometry import trace
from simulator.io import normalise_truth, read_frame
from simulator.optics import Numerics, SpotModel
from simulator.render import FrameRenderer, frame_shot_noise, place_windows, window_origins


def _by_hand_expected(scene, beam_tilt) -> tuple[np.ndarray, np.ndarray, object]:
    """Trace + SpotModel + placement written out from the physics numbers, not from the renderer."""
    traced = trace(scene, beam_tilt=beam_tilt)
    xy = np.array([(s.x_px, s.y_px) for s in traced.spots])
    origins = np.floor(xy - 15.5 + 0.5).astype(np.int64)
    model = SpotModel(1.5, 0.4, window=32, stop=False, numerics=Numerics())
    windows = model(np.array([s.seidel_rad for s in traced.spots]), xy - origins,
                    np.array([s.seidel_azimuth_rad for s in traced.spots]))
    frame = np.zeros((256, 256))
    lit = np.zeros((256, 256), bool)
    for w, (x0, y0), s in zip(windows, origins, traced.spots):
        frame[y0:y0 + 32, x0:x0 + 32] += s.relative_power * 2.0e6 * w
        lit[y0:y0 + 32, x0:x0 + 32] = True
    return frame, lit, traced


def test_scene_file_and_hand_built_pipeline_give_identical_frames() -> None:
    """Without shot noise the by-hand pipeline is DetectorNoise itself; with it, the frame sampler."""
    scene = small_scene(SCENE_49, ("noise.shot",))
    index = 6
    image, truth = FrameRenderer(scene)(index)
    jitter, _, detector = frame_rng(20240049, index).spawn(3)
    z = jitter.standard_normal(2)
    tilt = ((0.05 * (index / 9.0) + 2.0 * z[0]) * 1e-6, (0.0 * (index / 9.0) + 2.0 * z[1]) * 1e-6)
    expected, lit, traced = _by_hand_expected(scene, tilt)
    noise = DetectorNoise(background=Background(20.0), full_well=FullWell(20000.0), read=ReadNoise(5.0),
                          gain=Gain(5.0, 100.0), adc=Adc(12))
    assert np.array_equal(image, noise(expected, detector, dtype=np.float32))
    assert truth["beam_tilt_rad"] == list(tilt)
    assert truth["spacing_px"] == traced.spacing_px

    image, _ = FrameRenderer(small_scene(SCENE_49))(index)
    _, _, detector = frame_rng(20240049, index).spawn(3)
    values = frame_shot_noise(expected + 20.0, lit, 20.0, detector)
    for stage in (FullWell(20000.0), ReadNoise(5.0), Gain(5.0, 100.0), Adc(12)):
        values = stage(values, detector)
    assert np.array_equal(image, values.astype(np.float32))


def test_placement_neither_loses_nor_doubles_light() -> None:
    """Frame sum over each window = spot power x window sum, also for overlapping and clipped windows."""
    rng = np.random.default_rng(1)
    windows = rng.random((3, 32, 32))
    xy = np.array([[40.3, 50.7], [52.9, 61.2], [3.4, 60.0]])  # the 2nd overlaps the 1st, the 3rd is clipped
    origins, centres = window_origins(xy, 32)
    assert np.all(np.abs(centres - 15.5) <= 0.5)
    assert np.allclose(origins + centres, xy, rtol=0, atol=1e-13)
    power = np.array([1.0e5, 2.5e4, 7.0e3])
    frame = np.zeros((100, 120))
    lit = place_windows(frame, windows, origins, power)
    inside = np.array([x0 >= 0 for x0, _ in origins])
    total = sum(p * w.sum() for p, w, ok in zip(power, windows, inside) if ok)
    x0, y0 = origins[2]
    total += power[2] * windows[2][:, -x0:].sum()
    assert frame.sum() == pytest.approx(total, rel=1e-13)
    assert lit.sum() == np.count_nonzero(frame)


def test_rendered_windows_hold_spot_power_times_energy_fraction() -> None:
    renderer = FrameRenderer(quiet_scene(overrides=["ghosts.max_order=2"]))
    image, truth = renderer(0)
    expected = renderer.expected_frame(renderer.spot_windows(renderer.trace(renderer.tilts(
        0, renderer.streams(0)))))[0]
    for spot in truth["spots"]:
        x0, y0 = spot["window_origin_px"]
        assert expected[y0:y0 + 32, x0:x0 + 32].sum() == pytest.approx(spot["power"] * spot["energy_in_window"],
                                                                         rel=1e-12)
        assert spot["power"] == spot["relative_power"] * 2.0e6
        assert 1 - 1e-6 < spot["energy_in_window"] < 1 + 1e-6
    assert expected.sum() == pytest.approx(sum(s["power"] * s["energy_in_window"] for s in truth["spots"]),
                                           rel=1e-12)


def test_frame_is_identical_alone_in_a_campaign_and_with_two_workers(tmp_path: Path) -> None:
    scene = small_scene(SCENE_49)
    renderer = FrameRenderer(scene)
    alone, truth = FrameRenderer(scene)(1)
    kwargs = dict(scene_hash=scene.scene_hash, seed=renderer.seed, progress=False,
                  compression=renderer.compression)
    run_campaign(renderer, 3, tmp_path / "serial", **kwargs)
    run_campaign(renderer, 3, tmp_path / "pool", workers=2, **kwargs)
    for name in ("frame_000000.exr", "frame_000001.exr", "frame_000002.exr"):
        assert (tmp_path / "serial" / name).read_bytes() == (tmp_path / "pool" / name).read_bytes()
    image, back = read_frame(tmp_path / "pool" / "frame_000001.exr")
    assert np.array_equal(image, alone)
    assert back == normalise_truth(truth)


def test_renderer_pickles_without_its_spot_model_and_renders_the_same() -> None:
    renderer = FrameRenderer(quiet_scene())
    first = renderer(2)[0]
    assert renderer._model is not None
    clone = pickle.loads(pickle.dumps(renderer))
    assert clone._model is None
    assert np.array_equal(clone(2)[0], first)


def test_truth_reads_back_exactly_from_the_exr(tmp_path: Path) -> None:
    scene = small_scene(SCENE_49, overrides=["ghosts.max_order=2"])
    renderer = FrameRenderer(scene)
    run_campaign(renderer, 1, tmp_path, start=5, scene_hash=scene.scene_hash, seed=renderer.seed,
                 progress=False, compression=renderer.compression)
    image, back = read_frame(tmp_path / "frame_000005.exr")
    direct, truth = renderer(5)
    assert np.array_equal(image, direct)
    assert back == normalise_truth(truth)
    assert back["frame_index"] == 5 and back["seed"] == 20240049 and back["scene_hash"] == scene.scene_hash
    assert isinstance(back["spots"][0]["position_px"][0], float)
    assert [s["path"] for s in back["spots"]] == ["front", "rear", "ghost2"]


@pytest.mark.parametrize("path", sorted(SCENES.glob("*.toml")), ids=lambda p: p.stem)
def test_every_scene_renders_a_full_frame(path: Path) -> None:
    """Full 2048 x 2048 frames; the spots sit where the truth says (CoG within 1 px: coma moves it)."""
    renderer = FrameRenderer.from_file(path)
    image, truth = renderer(0)
    det = renderer.scene.detector
    assert image.shape == (det.height_px, det.width_px) and image.dtype == np.float32
    assert np.all(np.isfinite(image))
    assert truth["spacing_px"] == pytest.approx(trace(renderer.scene, tuple(truth["beam_tilt_rad"])).spacing_px,
                                                abs=0.0)
    level = float(np.median(image))
    for spot in truth["spots"][:2]:
        x, y = spot["position_px"]
        r0, c0 = int(round(y)) - 8, int(round(x)) - 8
        crop = image[r0:r0 + 17, c0:c0 + 17].astype(np.float64) - level
        crop = np.clip(crop, 0.0, None)
        cy = (crop.sum(axis=1) * np.arange(r0, r0 + 17)).sum() / crop.sum()
        cx = (crop.sum(axis=0) * np.arange(c0, c0 + 17)).sum() / crop.sum()
        assert np.hypot(cx - x, cy - y) < 1.0
