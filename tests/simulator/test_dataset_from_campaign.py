"""A data set cut from rendered campaign frames: labels consistent with the frames' truth, windows in
photo-electrons, no frame split across splits, readable by both loaders, reproducible, bad input refused."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from stat_checks import check_sd

from estimator.base import window_frame_seidel
from estimator.net.data import load_split as load_tensors
from simulator.campaign import run_campaign
from simulator.cli import main
from simulator.dataset import SPLITS, load_split
from simulator.dataset.from_campaign import ConversionConfig, convert_campaigns, open_campaign
from simulator.dataset.generate import cog
from simulator.detection import window_origins
from simulator.io import read_frame
from simulator.io.atomic import file_sha256
from simulator.render import FrameRenderer
from simulator.scene import load_scene

SCENES = Path(__file__).resolve().parents[2] / "scenes"
SCENE_49, SCENE_115 = SCENES / "wedge-49px.toml", SCENES / "wedge-115px.toml"


def _render(scene_path: Path, overrides: list[str], n: int, out: Path) -> Path:
    renderer = FrameRenderer(load_scene(scene_path, overrides))
    run_campaign(renderer, n, out, scene_hash=renderer.scene.scene_hash, seed=renderer.seed, progress=False,
                 compression=renderer.compression)
    return out


@pytest.fixture(scope="module")
def campaigns(tmp_path_factory) -> list[Path]:
    """Full-size frames of both benches (ADU frames, the scenes' own noise): 4 of the 49 px scene, and 2 of
    the 115 px scene rendered with another seed."""
    root = tmp_path_factory.mktemp("campaigns")
    return [_render(SCENE_49, [], 4, root / "w49"), _render(SCENE_115, ["sequence.seed=7"], 2, root / "w115")]


@pytest.fixture(scope="module")
def converted(campaigns, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("converted") / "ds"
    assert main(["dataset-from-campaign", *map(str, campaigns), "--out", str(out), "--val-fraction", "0.2",
                 "--test-fraction", "0.2", "--seed", "1", "--scene", str(SCENE_49), "--scene", str(SCENE_115),
                 "--no-progress"]) == 0
    return out


def _all(directory: Path) -> dict[str, np.ndarray]:
    parts = [load_split(directory, split) for split in SPLITS]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def test_labels_match_the_frame_truth_and_windows_are_photo_electrons(converted, campaigns):
    data = _all(converted)
    manifest = json.loads((converted / "manifest.json").read_text())
    scenes = [load_scene(SCENE_49), load_scene(SCENE_115, ["sequence.seed=7"])]
    for k in range(data["index"].size):
        folder, scene = campaigns[data["campaign"][k]], scenes[data["campaign"][k]]
        adu, truth = read_frame(folder / f"frame_{data['frame_index'][k]:06d}.exr")
        spot = next(s for s in truth["spots"] if s["path"] == data["path"][k])
        ox, oy = data["origin_xy"][k]
        # Window-local truth plus the integer origin is the frame truth (one float64 addition).
        np.testing.assert_allclose(data["truth_xy"][k] + data["origin_xy"][k], spot["position_px"], rtol=0, atol=1e-12)
        # Photo-electrons: exactly (ADU - offset) * gain of the frame's pixels at the origin.
        adc = scene.detector.adc
        expected = (adu[oy:oy + 32, ox:ox + 32].astype(np.float64) - adc.offset_adu) * adc.gain_e_per_adu
        np.testing.assert_array_equal(data["windows"][k], expected.astype(np.float32))
        # ... at the synthetic set's scale: the window's light is the spot's e- within 5 noise sigmas.
        light = data["windows"][k].sum(dtype=np.float64) - 32 * 32 * data["background_e"][k]
        sigma = math.sqrt(spot["power"] + 32 * 32 * (data["background_e"][k] + data["read_noise_e"][k] ** 2))
        assert abs(light - spot["power"] * data["energy_in_window"][k]) < 5 * sigma
        assert data["signal_e"][k] == spot["power"] and data["scene_hash"][k] == truth["scene_hash"]
        # Seidel in the window frame: the spots lie at azimuth ~pi, which flips coma and tilt.
        field_s = np.array([spot["seidel_rad"]])
        assert abs(abs(spot["seidel_azimuth_rad"]) - math.pi) < 0.02
        framed = window_frame_seidel(field_s, spot["seidel_azimuth_rad"], 0.02)[0]
        np.testing.assert_array_equal(data["seidel"][k], framed)
        np.testing.assert_array_equal(data["seidel"][k] * [1, -1, 1, 1, -1], field_s[0])
    # Windows are cut around the detected positions, as the bench's estimators get them.
    np.testing.assert_array_equal(data["origin_xy"], window_origins(data["detected_xy"], 32, (2048, 2048))[0])
    assert np.max(np.hypot(*(data["detected_xy"] - data["truth_xy"] - data["origin_xy"]).T)) < 0.5
    np.testing.assert_array_equal(data["cog_xy"], cog(data["windows"]))
    np.testing.assert_array_equal(data["bias_xy"], data["cog_xy"] - data["truth_xy"])
    assert data["truth_xy"].dtype == np.float64 and data["windows"].dtype == np.float32
    assert manifest["skipped"] == [] and manifest["n"] == data["index"].size == 12


def test_frames_are_never_split_across_splits(converted):
    manifest = json.loads((converted / "manifest.json").read_text())
    frames = {}
    for split in SPLITS:
        d = load_split(converted, split)
        keys = list(zip(d["campaign"].tolist(), d["frame_index"].tolist()))
        frames[split] = set(keys)
        # Each frame of a split brings exactly its front and rear spot; index = 2 g + (0 front, 1 rear).
        assert sorted(keys) == sorted(k for k in frames[split] for _ in range(2))
        assert np.all(d["index"] % 2 == (d["path"] == "rear"))
        assert len(frames[split]) == manifest["split_frames"][split]
    assert manifest["split_frames"] == {"train": 4, "val": 1, "test": 1}
    assert not (frames["train"] & frames["val"] or frames["train"] & frames["test"] or frames["val"] & frames["test"])
    assert frames["train"] | frames["val"] | frames["test"] == {(0, 0), (0, 1), (0, 2), (0, 3), (1, 0), (1, 1)}


def test_manifest_records_the_campaigns_and_both_loaders_read_the_set(converted, campaigns):
    manifest = json.loads((converted / "manifest.json").read_text())
    for record, folder in zip(manifest["campaigns"], campaigns):
        campaign = json.loads((folder / "manifest.json").read_text())
        assert record["scene_hash"] == campaign["scene_hash"]
        assert record["manifest_sha256"] == file_sha256(folder / "manifest.json")
        assert record["n_frames"] == record["n_used"] == len(campaign["frames"])
    for split in SPLITS:
        arrays = load_split(converted, split, verify=True)
        tensors = load_tensors(converted, split)
        np.testing.assert_array_equal(tensors.windows.numpy(), arrays["windows"])
        np.testing.assert_array_equal(tensors.bias_px.numpy(), arrays["bias_xy"].astype(np.float32))
        np.testing.assert_array_equal(tensors.index.numpy(), arrays["index"])
        assert arrays["windows"].shape[1:] == (32, 32) and manifest["split_sizes"][split] == len(tensors)


def test_conversion_is_reproducible_and_options_change_only_what_they_say(converted, campaigns, tmp_path):
    opened = [open_campaign(campaigns[0], SCENE_49), open_campaign(campaigns[1], SCENE_115)]
    config = ConversionConfig(val_fraction=0.2, test_fraction=0.2, seed=1)
    again = convert_campaigns(opened, tmp_path / "again", config, progress=False)
    assert again == json.loads((converted / "manifest.json").read_text())
    assert (tmp_path / "again" / "manifest.json").read_bytes() == (converted / "manifest.json").read_bytes()
    # Truth-centred windows with a 5 % condition error: the same frames and truth, the condition perturbed.
    other = ConversionConfig(val_fraction=0.2, test_fraction=0.2, seed=1, centres="truth", relative_error=0.05)
    convert_campaigns(opened, tmp_path / "other", other, progress=False)
    a, b = _all(converted), _all(tmp_path / "other")
    np.testing.assert_array_equal(a["index"], b["index"])
    np.testing.assert_array_equal(a["truth_xy"] + a["origin_xy"], b["truth_xy"] + b["origin_xy"])
    np.testing.assert_array_equal(b["origin_xy"], window_origins(b["truth_xy"] + b["origin_xy"], 32, (2048, 2048))[0])
    np.testing.assert_array_equal(a["seidel"], b["seidel_truth"])
    # times 1 + 0.05 eps, eps ~ N(0, 1): the relative change has sd 0.05 about zero (chi-square, 1e-6)
    rel = b["seidel"].astype(np.float64) / b["seidel_truth"] - 1.0
    check_sd(rel.reshape(-1), 0.05, mean=0.0, p_false=1e-6)


def test_bad_input_is_refused_naming_it(campaigns, tmp_path):
    for bad, name in ((dict(val_fraction=0.0), "val_fraction"), (dict(test_fraction=1.0), "test_fraction"),
                      (dict(val_fraction=0.5, test_fraction=0.5), "val_fraction \\+ test_fraction"),
                      (dict(centres="peak"), "centres"), (dict(relative_error=-0.1), "relative_error")):
        with pytest.raises(ValueError, match=name):
            ConversionConfig(**bad)
    with pytest.raises(ValueError, match="cannot fill train"):
        ConversionConfig(val_fraction=0.4, test_fraction=0.4).split_counts(2)
    with pytest.raises(ValueError, match="scene hash"):
        open_campaign(campaigns[0], SCENE_49, ["laser.signal_e=1e6"])
    once = open_campaign(campaigns[0], SCENE_49)
    with pytest.raises(ValueError, match="leak across splits"):
        convert_campaigns([once, once], tmp_path / "twice", progress=False)
    assert main(["dataset-from-campaign", str(tmp_path), "--out", str(tmp_path / "x"), "--no-progress"]) == 2
