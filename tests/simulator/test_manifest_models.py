"""The typed manifests and their one reader each: :class:`simulator.dataset.model.Dataset` and
:class:`simulator.campaign.model.Campaign`. A manifest read and written back gives the same bytes (floats
bit for bit); a bad field is refused with a one-line project error naming the file and the field."""
from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from simulator.campaign import run_campaign
from simulator.campaign.manifest import Manifest
from simulator.campaign.model import Campaign, CampaignManifest, RecordedFrame
from simulator.campaign.synthetic import GaussianSpotFrames
from simulator.campaign.verified import BadFrameError, recorded_frames
from simulator.dataset import DatasetConfig, generate
from simulator.dataset.manifest import load_shard, read_manifest, split_entries, verified_paths, write_manifest
from simulator.dataset.model import Dataset, DatasetManifest, ShardEntry
from simulator.dataset.shards import write_shard
from simulator.errors import ChecksumError, InputError

SEED = 7


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """A finished 30-spot synthetic data set (train shards of 8, 8, 6; val 4; test 4); copy before changing."""
    out = tmp_path_factory.mktemp("manifest-models") / "ds"
    generate(DatasetConfig(n=30, seed=1, shard_size=8), out, progress=False)
    return out


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> Path:
    """Three small synthetic frames written by :func:`run_campaign`."""
    out = tmp_path_factory.mktemp("manifest-models") / "campaign"
    run_campaign(GaussianSpotFrames(seed=SEED, shape=(32, 32)), 3, out, scene_hash="test-scene", seed=SEED,
                 progress=False)
    return out


def _copy(folder: Path, to: Path) -> Path:
    to.mkdir()
    for path in folder.iterdir():
        (to / path.name).write_bytes(path.read_bytes())
    return to


def _rewrite(folder: Path, change) -> None:
    manifest = json.loads((folder / "manifest.json").read_text())
    change(manifest)
    (folder / "manifest.json").write_text(json.dumps(manifest))


def _float_bits(value) -> list[int]:
    """Every float in a JSON value, as its 64 bits, in a fixed order."""
    if isinstance(value, dict):
        return [b for key in sorted(value) for b in _float_bits(value[key])]
    if isinstance(value, list):
        return [b for item in value for b in _float_bits(item)]
    if isinstance(value, float):
        return [struct.unpack("<Q", struct.pack("<d", value))[0]]
    return []


# --- data set ------------------------------------------------------------------------------------------


def test_a_dataset_manifest_round_trips_byte_for_byte_with_its_floats(dataset):
    raw = (dataset / "manifest.json").read_bytes()
    data = json.loads(raw)
    model = DatasetManifest.from_dict(data)
    assert model.to_dict() == data and model.to_json() == raw
    assert _float_bits(model.to_dict()) == _float_bits(data) and _float_bits(data)  # the config holds floats
    opened = Dataset.open(dataset)
    assert opened.manifest.to_json() == raw and opened.manifest.complete is True and opened.manifest.seed == 1
    assert read_manifest(dataset) == data


def test_awkward_floats_and_unknown_keys_survive_the_model_unchanged():
    data = {"format": "doublespot-dataset/1", "complete": True, "files": [],
            "config": {"a": 0.1 + 0.2, "b": 1e-310, "c": 5e-324, "d": 1.7976931348623157e308, "e": -0.0, "k": 3},
            "future_field": {"nested": [2.0000000000000004, 1]}}
    model = DatasetManifest.from_dict(data)
    again = json.loads(model.to_json())
    assert again == data and _float_bits(again) == _float_bits(data)
    assert isinstance(again["config"]["k"], int) and isinstance(again["future_field"]["nested"][0], float)
    legacy = {"format": "doublespot-dataset/1", "files": []}  # written before the complete field existed
    assert DatasetManifest.from_dict(legacy).to_dict() == legacy and DatasetManifest.from_dict(legacy).complete


def test_dataset_open_reads_entries_and_checks_each_shard_on_use(dataset, tmp_path):
    opened = Dataset.open(dataset)
    assert [e.name for e in opened.entries("train")] == ["train-000.npz", "train-001.npz", "train-002.npz"]
    assert all(isinstance(e, ShardEntry) for e in opened.manifest.files)
    assert opened.manifest.splits == ["test", "train", "val"]
    assert len(opened.load_shard(opened.entries("val")[0])["index"]) == 4
    assert verified_paths(dataset, "train") == opened.verified_paths("train")
    entry = split_entries(read_manifest(dataset), "val", dataset)[0]  # the dict wrappers still work
    assert len(load_shard(dataset, entry)["index"]) == 4
    copy = _copy(dataset, tmp_path / "ds")
    write_shard(copy / "val-000.npz", {"index": np.arange(4)})
    reopened = Dataset.open(copy)  # opening reads the manifest only; the shard is checked when it is used
    with pytest.raises(ChecksumError, match=r"val-000.npz': sha256 .* differs from"):
        reopened.load_shard(reopened.entries("val")[0])
    with pytest.raises(InputError, match="split = 'nope'"):
        reopened.entries("nope")


@pytest.mark.parametrize(("change", "message"), [
    (lambda m: m["files"][1].update(sha256="XYZ"), r"files\[1\]\.sha256 = 'XYZ': must be 64 lower-case hex digits"),
    (lambda m: m["files"][0].update(n=-1), r"files\[0\]\.n = -1: must be a sample count >= 0"),
    (lambda m: m["files"][0].update(n=True), r"files\[0\]\.n = True: must be a sample count >= 0"),
    (lambda m: m["files"][0].update(split="val"), r"files\[0\]\.split = 'val': must be the split of 'train-000.npz'"),
    (lambda m: m["files"][2].pop("name"), r"files\[2\]\.name: required field is missing"),
    (lambda m: m.update(files={}), r"files = \{\}: must be a list of shard records"),
    (lambda m: m.update(seed="1"), r"seed = '1': must be an integer >= 0"),
    (lambda m: m.update(format="other/1"), r"format 'other/1', expected 'doublespot-dataset/1'"),
    (lambda m: m.update(complete=False), r"complete = false: the generation of this data set did not finish"),
])
def test_a_bad_dataset_field_is_refused_naming_the_file_and_the_field(dataset, tmp_path, change, message):
    copy = _copy(dataset, tmp_path / "ds")
    _rewrite(copy, change)
    with pytest.raises(InputError, match=message) as caught:
        Dataset.open(copy)
    assert str(copy / "manifest.json") in str(caught.value) and "\n" not in str(caught.value)
    with pytest.raises(InputError, match=message):
        read_manifest(copy)


def test_dataset_open_names_a_missing_folder_or_manifest(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        Dataset.open(tmp_path / "nowhere")
    with pytest.raises(InputError, match="holds no manifest.json"):
        Dataset.open(tmp_path)
    (tmp_path / "manifest.json").write_text("[1, 2]")
    with pytest.raises(InputError, match="format 'list', expected"):
        Dataset.open(tmp_path)


def test_written_manifests_are_what_the_reader_reads(dataset, tmp_path):
    copy = _copy(dataset, tmp_path / "ds")
    written = write_manifest(copy, {"seed": 3, "sizes": {"train": 22}})
    assert Dataset.open(copy).manifest.to_dict() == written
    with pytest.raises(InputError, match="seed = -3: must be an integer >= 0"):
        write_manifest(copy, {"seed": -3})  # a writer never leaves a manifest its reader refuses


# --- campaign ------------------------------------------------------------------------------------------


def test_a_campaign_manifest_round_trips_byte_for_byte(campaign):
    raw = (campaign / "manifest.json").read_bytes()
    model = CampaignManifest.from_dict(json.loads(raw))
    assert model.to_json() == raw
    assert model.to_manifest().to_dict() == json.loads(raw)  # the in-memory manifest a run updates
    loaded = Manifest.load(campaign)
    assert loaded is not None and loaded.to_dict() == json.loads(raw)


def test_campaign_open_lists_the_recorded_frames_by_index_and_reads_them_checked(campaign, tmp_path):
    opened = Campaign.open(campaign)
    assert [f.index for f in opened.frames] == [0, 1, 2] and opened.frames[1].file == "frame_000001.exr"
    assert isinstance(opened.frames[0], RecordedFrame) and opened.identity.seed == SEED
    manifest, frames = recorded_frames(campaign)  # the wrapper: same frames, plain tuples compare equal
    assert frames == list(opened.frames) and frames[0] == (0, "frame_000000.exr", opened.frames[0].sha256)
    assert manifest.identity == opened.identity
    image, truth = opened.read_frame(opened.frames[2])
    assert image.shape == (32, 32) and truth.frame_index == 2 and truth.spots[0].path == "spot-0"
    copy = _copy(campaign, tmp_path / "c")
    (copy / "frame_000001.exr").write_bytes((copy / "frame_000000.exr").read_bytes())
    with pytest.raises(BadFrameError, match="frame_000001.exr': sha256"):
        Campaign.open(copy).read_frame(Campaign.open(copy).frames[1])


@pytest.mark.parametrize(("change", "message"), [
    (lambda m: m["frames"]["frame_000001.exr"].update(sha256="0"), r"frames\.frame_000001\.exr\.sha256 = '0'"),
    (lambda m: m["frames"]["frame_000000.exr"].pop("index"), r"frames\.frame_000000\.exr\.index: required field"),
    (lambda m: m.update(seed=1.5), r"seed = 1.5: must be an integer >= 0"),
    (lambda m: m.update(status="done"), r"status = 'done': must be one of running, interrupted, complete"),
    (lambda m: m.update(requested=[[3, 1]]), r"requested = \[\[3, 1\]\]: must be a list of \[start, stop\]"),
    (lambda m: m.update(format="doublespot-dataset/1"), r"format 'doublespot-dataset/1' version 1, expected"),
    (lambda m: m.update(frames={}), r"records no finished frame"),
])
def test_a_bad_campaign_field_is_refused_naming_the_file_and_the_field(campaign, tmp_path, change, message):
    copy = _copy(campaign, tmp_path / "c")
    _rewrite(copy, change)
    with pytest.raises(InputError, match=message) as caught:
        Campaign.open(copy, "CAMPAIGN_DIR:")
    assert str(caught.value).startswith("CAMPAIGN_DIR: ") and "\n" not in str(caught.value)
    with pytest.raises(InputError, match=message):
        recorded_frames(copy)


def test_campaign_open_names_a_missing_folder_manifest_or_unreadable_json(tmp_path):
    with pytest.raises(InputError, match="SCENE_OR_DIR .*nowhere' does not exist"):
        Campaign.open(tmp_path / "nowhere", "SCENE_OR_DIR")
    with pytest.raises(InputError, match="has no manifest.json"):
        Campaign.open(tmp_path)
    (tmp_path / "manifest.json").write_text("{ not json")
    with pytest.raises(InputError, match="manifest.json' is not readable JSON"):
        Campaign.open(tmp_path)
    with pytest.raises(InputError, match="not a readable doublespot campaign manifest"):
        Manifest.load(tmp_path)


# --- frame truth and the bench pipeline ----------------------------------------------------------------


def test_the_typed_truth_holds_the_header_values_bit_for_bit(campaign, tmp_path):
    from simulator.io import read_truth, write_frame
    from simulator.io.exr import read_frame_truth

    path = campaign / "frame_000001.exr"
    truth = read_frame_truth(path)
    plain = read_truth(path)
    assert truth.to_dict() == plain and _float_bits(truth.to_dict()) == _float_bits(plain)
    assert truth.frame_index == 1 and truth.spot("spot-1").position_px == plain["spots"][1]["position_px"]
    awkward = {"scene_hash": "s", "seed": 0, "frame_index": 0, "spots": [
        {"path": "front", "position_px": [0.1 + 0.2, 5e-324], "seidel_rad": [1, -0.0, 1e300, 2.5, 3],
         "power": 7, "window_origin_px": [4, 5], "extra": [1.0000000000000002]}]}
    write_frame(tmp_path / "f.exr", np.zeros((4, 4)), awkward)
    back = read_frame_truth(tmp_path / "f.exr")
    assert back.to_dict() == read_truth(tmp_path / "f.exr")
    assert _float_bits(back.to_dict()) == _float_bits({**awkward, "software_version": back.software_version})
    assert isinstance(back.spots[0].power, int) and isinstance(back.spots[0].seidel_rad[0], int)
    with pytest.raises(InputError, match="no spot 'rear' \\(it has front\\)"):
        back.pair()


def test_a_bad_truth_field_is_refused_naming_the_frame_and_the_field(tmp_path):
    import OpenEXR

    from simulator.io import FrameFormatError
    from simulator.io.exr import read_frame_truth

    truth = {"scene_hash": "s", "seed": 0, "frame_index": -1, "software_version": "1",
             "spots": [{"path": "front", "position_px": [1.0, 2.0, 3.0], "seidel_rad": [0.0] * 5, "power": 1.0}]}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              "doublespot_truth": json.dumps(truth)}
    OpenEXR.File(header, {"Y": np.zeros((4, 4), np.float32)}).write(str(tmp_path / "bad.exr"))
    with pytest.raises(FrameFormatError, match=r"bad.exr': header 'doublespot_truth': frame_index = -1: must be an "
                                               r"integer >= 0; spots\[0\]\.position_px = \[1.0, 2.0, 3.0\]: must be 2"):
        read_frame_truth(tmp_path / "bad.exr")


def test_the_pipeline_refuses_or_hands_back_a_bad_frame(campaign, tmp_path):
    from simulator.campaign.pipeline import bench_frames
    from simulator.scene import load_scene

    scene = load_scene(Path(__file__).resolve().parents[2] / "scenes" / "wedge-49px.toml")
    copy = _copy(campaign, tmp_path / "c")
    (copy / "frame_000001.exr").unlink()
    opened = Campaign.open(copy)
    with pytest.raises(BadFrameError, match=r"^SCENE_OR_DIR: .*frame_000001.exr' is recorded in manifest.json but "
                                            r"missing \(a note\)$"):
        list(bench_frames(opened, scene, frames=opened.frames[1:2], argument="SCENE_OR_DIR", note="a note"))
    [frame] = bench_frames(opened, scene, frames=opened.frames[1:2], skip_bad_frames=True)
    assert frame.frame.file == "frame_000001.exr" and isinstance(frame.error, BadFrameError) and not frame.has_pair
