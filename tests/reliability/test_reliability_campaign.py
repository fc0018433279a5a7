"""Campaign consumers check every frame against the sha256 its campaign manifest records while reading it:
a changed or missing frame stops ``spacing`` and ``dataset-from-campaign`` with its name, or is left out and
counted under ``--skip-bad-frames``; unrecorded files are never read."""
from __future__ import annotations

import json

import pytest
from reliability_helpers import SCENE_49, copy, fails, snapshot, succeeds

from simulator.campaign.verified import BadFrameError, read_recorded_frame, recorded_frames
from simulator.io import read_frame, write_frame

SPACING = ["--scene", SCENE_49, "--estimators", "cog", "--no-figures"]
CONVERT = ["--scene", SCENE_49, "--test-fraction", "0", "--val-fraction", "0.4", "--no-progress"]


def _tamper(folder, name="frame_000001.exr"):
    """Rewrite a frame as a valid EXR whose pixels differ (one pixel + 1 e-): only its sha256 tells."""
    image, truth = read_frame(folder / name)
    image = image.copy()
    image[0, 0] += 1.0
    write_frame(folder / name, image, truth)


@pytest.fixture
def tampered(campaign, tmp_path):
    folder = copy(campaign, tmp_path / "w49")
    _tamper(folder)
    return folder


def test_spacing_stops_on_a_rewritten_frame_naming_it(capsys, tampered, tmp_path):
    fails(capsys, ["spacing", tampered, "--out", tmp_path / "out", *SPACING], "frame_000001.exr",
          "differs from", "recorded in manifest.json", "--skip-bad-frames")
    assert not (tmp_path / "out" / "spacing.json").exists()


def test_spacing_skips_and_counts_a_rewritten_frame_when_asked(capsys, tampered, tmp_path):
    capsys.readouterr()
    succeeds(capsys, ["spacing", tampered, "--out", tmp_path / "out", "--skip-bad-frames", *SPACING])
    entry = json.loads((tmp_path / "out" / "spacing.json").read_text())["bench"]["wedge-49px"]
    assert entry["n_bad_frames"] == 1 and entry["bad_frames"] == ["frame_000001.exr"]
    assert entry["estimators"]["cog"]["n_frames"] == 2


def test_spacing_names_a_missing_frame_and_ignores_unrecorded_files(capsys, campaign, tmp_path):
    folder = copy(campaign, tmp_path / "w49")
    (folder / "frame_000009.exr").write_bytes((folder / "frame_000000.exr").read_bytes())  # not recorded
    succeeds(capsys, ["spacing", folder, "--out", tmp_path / "out", *SPACING])
    entry = json.loads((tmp_path / "out" / "spacing.json").read_text())["bench"]["wedge-49px"]
    assert entry["estimators"]["cog"]["n_frames"] == 3
    (folder / "frame_000002.exr").unlink()
    fails(capsys, ["spacing", folder, "--out", tmp_path / "out2", *SPACING],
          "frame_000002.exr' is recorded in manifest.json but missing")


def test_dataset_from_campaign_stops_on_a_rewritten_frame_and_writes_nothing(capsys, tampered, tmp_path):
    out = tmp_path / "ds"
    fails(capsys, ["dataset-from-campaign", tampered, "--out", out, *CONVERT], "CAMPAIGN_DIR", "frame_000001.exr",
          "differs from")
    assert not (out / "manifest.json").exists() and not list(out.glob("*.npz"))


def test_dataset_from_campaign_skips_a_bad_frame_when_asked(capsys, tampered, tmp_path):
    out = tmp_path / "ds"
    text = succeeds(capsys, ["dataset-from-campaign", tampered, "--out", out, "--skip-bad-frames", *CONVERT])
    assert "1 of them bad frames" in text
    manifest = json.loads((out / "manifest.json").read_text())
    bad = [s for s in manifest["skipped"] if s["reason"].startswith("bad frame")]
    assert [s["frame_index"] for s in bad] == [1] and manifest["complete"] is True and manifest["n"] == 4


def test_dataset_from_campaign_refuses_a_folder_holding_another_data_set(capsys, campaign, dataset, tmp_path):
    out = copy(dataset, tmp_path / "ds")
    before = snapshot(out)
    fails(capsys, ["dataset-from-campaign", campaign, "--out", out, *CONVERT], "holds another data set", "--overwrite")
    assert snapshot(out) == before


def test_the_reader_checks_each_frame_against_its_record(tampered):
    _, frames = recorded_frames(tampered)
    assert [f[1] for f in frames] == ["frame_000000.exr", "frame_000001.exr", "frame_000002.exr"]
    image, truth = read_recorded_frame(tampered, *frames[0][1:])
    assert truth["frame_index"] == 0
    with pytest.raises(BadFrameError, match="frame_000001.exr") as info:
        read_recorded_frame(tampered, *frames[1][1:])
    assert info.value.path.name == "frame_000001.exr"
