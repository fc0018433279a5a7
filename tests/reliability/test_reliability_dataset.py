"""The data set's manifest is the source of truth: loaders use only the files it lists, each checked against
its sha256; an unfinished generation is refused; a folder holding another data set is refused (or cleaned
with --overwrite) and no stale shard survives a regeneration."""
from __future__ import annotations

import importlib
import json

import numpy as np
import pytest
from reliability_helpers import TRAIN_ARGS, copy, fails, snapshot, succeeds

from estimator.net.data import load_split as load_tensors
from estimator.net.data import shard_paths
from simulator.dataset import DatasetConfig, generate, load_split
from simulator.dataset.shards import write_shard
from simulator.errors import ChecksumError, InputError, RefusedError

generate_module = importlib.import_module("simulator.dataset.generate")  # the package re-exports generate()
EVALUATE = ["--estimators", "cog", "--conditions-n", "0", "--sensitivity-n", "1", "--no-figures"]


def _manifest(folder):
    return json.loads((folder / "manifest.json").read_text())


def _rewrite(folder, name, change):
    """Rewrite shard ``name`` as a valid shard with ``change(arrays)`` applied (a different sha256)."""
    with np.load(folder / name) as z:
        arrays = {k: z[k] for k in z.files}
    change(arrays)
    write_shard(folder / name, arrays)


def test_a_smaller_set_into_an_old_folder_is_refused_and_overwrite_leaves_no_stale_shard(capsys, tmp_path):
    out = tmp_path / "ds"
    succeeds(capsys, ["dataset", "--n", "60", "--seed", "1", "--shard-size", "8", "--out", out, "--no-progress"])
    assert (out / "train-005.npz").exists()
    before = snapshot(out)
    fails(capsys, ["dataset", "--n", "30", "--seed", "1", "--shard-size", "8", "--out", out, "--no-progress"],
          str(out), "holds another data set (synthetic data set, n = 60, seed = 1", "--overwrite")
    assert snapshot(out) == before  # nothing changed
    succeeds(capsys, ["dataset", "--n", "30", "--seed", "1", "--shard-size", "8", "--out", out, "--no-progress",
                      "--overwrite"])
    listed = {f["name"] for f in _manifest(out)["files"]}
    assert {p.name for p in out.iterdir()} == listed | {"manifest.json", "summary.json"}
    assert "train-005.npz" not in listed and len(load_tensors(out, "train")) == 22


def test_the_same_set_regenerates_in_place_with_the_same_bytes(capsys, dataset, tmp_path):
    out = copy(dataset, tmp_path / "ds")
    (out / "train-009.npz").write_bytes((out / "train-000.npz").read_bytes())  # a stray shard
    succeeds(capsys, ["dataset", "--n", "30", "--seed", "1", "--shard-size", "8", "--out", out, "--no-progress"])
    ours, theirs = snapshot(out), snapshot(dataset)
    ours.pop("summary.json"), theirs.pop("summary.json")  # timings
    assert ours == theirs and _manifest(out)["complete"] is True


def test_an_interrupted_generation_is_refused_by_every_loader_until_rerun(capsys, dataset, tmp_path, monkeypatch):
    out = tmp_path / "ds"
    real, calls = generate_module.make_samples, []

    def dies_on_the_second_shard(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(generate_module, "make_samples", dies_on_the_second_shard)
    with pytest.raises(KeyboardInterrupt):
        generate(DatasetConfig(n=30, seed=1, shard_size=8), out, progress=False)
    monkeypatch.setattr(generate_module, "make_samples", real)
    manifest = _manifest(out)
    assert manifest["complete"] is False and manifest["files"] == [] and not (out / "summary.json").exists()
    with pytest.raises(InputError, match="complete = false"):
        load_split(out, "train")
    fails(capsys, ["train", "--data", out, "--out", tmp_path / "run", *TRAIN_ARGS], "complete = false")
    fails(capsys, ["evaluate", "--data", out, "--out", tmp_path / "ev", *EVALUATE], "complete = false")
    assert not (tmp_path / "run").exists() and not (tmp_path / "ev" / "accuracy-vs-time.json").exists()
    # The same command again finishes it: the bytes of an uninterrupted run.
    succeeds(capsys, ["dataset", "--n", "30", "--seed", "1", "--shard-size", "8", "--out", out, "--no-progress"])
    assert (out / "manifest.json").read_bytes() == (dataset / "manifest.json").read_bytes()


def test_a_shard_rewritten_with_wrong_labels_stops_training(capsys, dataset, tmp_path):
    data = copy(dataset, tmp_path / "ds")

    def shift(arrays):
        arrays["bias_xy"] = arrays["bias_xy"] + 1.0

    _rewrite(data, "train-001.npz", shift)
    fails(capsys, ["train", "--data", data, "--out", tmp_path / "run", *TRAIN_ARGS], "train-001.npz",
          "differs from", "in manifest.json")
    assert not (tmp_path / "run").exists()
    with pytest.raises(ChecksumError, match="train-001.npz"):
        load_tensors(data, "train")


def test_evaluate_refuses_a_test_shard_with_shifted_truth(capsys, dataset, tmp_path):
    data = copy(dataset, tmp_path / "ds")

    def shift(arrays):
        arrays["truth_xy"] = arrays["truth_xy"] + 0.5

    _rewrite(data, "test-000.npz", shift)
    fails(capsys, ["evaluate", "--data", data, "--out", tmp_path / "ev", *EVALUATE], "test-000.npz", "sha256")
    assert not (tmp_path / "ev" / "accuracy-vs-time.json").exists()


def test_a_manifest_checksum_of_zeros_is_caught(capsys, dataset, tmp_path):
    data = copy(dataset, tmp_path / "ds")
    manifest = _manifest(data)
    manifest["files"][-1]["sha256"] = "0" * 64
    (data / "manifest.json").write_text(json.dumps(manifest))
    name = manifest["files"][-1]["name"]
    fails(capsys, ["evaluate", "--data", data, "--out", tmp_path / "ev", *EVALUATE], name,
          "differs from 0000000000000000...")


def test_a_missing_shard_and_a_malformed_manifest_name_the_file_and_field(dataset, tmp_path):
    data = copy(dataset, tmp_path / "ds")
    (data / "val-000.npz").unlink()
    with pytest.raises(InputError, match=r"val-000.npz' is listed in manifest.json but missing"):
        load_split(data, "val")
    manifest = _manifest(data)
    manifest["files"][0]["sha256"] = "xyz"
    (data / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(InputError, match=r"files\[0\]\.sha256 = 'xyz'"):
        load_split(data, "train")
    (data / "manifest.json").write_text("{ not json")
    with pytest.raises(InputError, match="manifest.json' is not readable JSON"):
        shard_paths(data, "train")


def test_an_unlisted_shard_is_never_read(dataset, tmp_path):
    data = copy(dataset, tmp_path / "ds")
    (data / "train-009.npz").write_bytes((data / "train-000.npz").read_bytes())
    assert [p.name for p in shard_paths(data, "train")] == ["train-000.npz", "train-001.npz", "train-002.npz"]
    assert len(load_split(data, "train")["index"]) == 22 and len(load_tensors(data, "train")) == 22


def test_dataset_refuses_a_campaign_folder_and_stray_shards(capsys, campaign, tmp_path):
    before = snapshot(campaign)
    with pytest.raises(RefusedError, match="not a data set's"):
        generate(DatasetConfig(n=30, seed=1), campaign, progress=False, overwrite=True)
    assert snapshot(campaign) == before
    stray = tmp_path / "stray"
    stray.mkdir()
    (stray / "train-000.npz").write_bytes(b"somebody's shard")
    fails(capsys, ["dataset", "--n", "30", "--out", stray, "--no-progress"],
          "shard files without a manifest (train-000.npz)")
    assert (stray / "train-000.npz").read_bytes() == b"somebody's shard"


def test_a_finished_manifest_says_complete_and_lists_every_shard(dataset):
    manifest = _manifest(dataset)
    assert manifest["complete"] is True
    assert [f["name"] for f in manifest["files"]] == ["train-000.npz", "train-001.npz", "train-002.npz",
                                                       "val-000.npz", "test-000.npz"]
