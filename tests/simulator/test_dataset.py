"""The synthetic data set: reproducibility, splits without leakage, labels, manifest, CLI."""
import json
import math

import numpy as np
import pytest

from simulator.dataset import DatasetConfig, generate, load_split, make_samples, split_indices
from simulator.dataset.cli import main as dataset_main
from simulator.dataset.generate import cog
from simulator.detector.snr import snr_db_of
from simulator.io.atomic import file_sha256 as sha256_of


@pytest.fixture(scope="module")
def small_config():
    return DatasetConfig(n=60, seed=7, shard_size=16)


@pytest.fixture(scope="module")
def written(tmp_path_factory, small_config):
    out = tmp_path_factory.mktemp("ds")
    summary = generate(small_config, out, progress=False)
    return out, summary


def test_split_sizes_follow_the_paper_ratio():
    cfg = DatasetConfig(n=50_000)
    assert cfg.split_sizes() == {"train": 35_000, "val": 7_500, "test": 7_500}


def test_splits_partition_the_indices_without_leakage(small_config):
    s = split_indices(small_config)
    all_idx = np.concatenate([s["train"], s["val"], s["test"]])
    assert np.array_equal(np.sort(all_idx), np.arange(small_config.n))
    assert not set(s["train"]) & set(s["test"]) and not set(s["val"]) & set(s["test"])


def test_no_sample_content_repeats_across_splits(written):
    out, _ = written
    seidel = {split: load_split(out, split)["seidel"] for split in ("train", "val", "test")}
    keys = [{tuple(row) for row in seidel[s]} for s in seidel]
    assert not keys[0] & keys[2] and not keys[1] & keys[2] and not keys[0] & keys[1]


def test_sample_depends_only_on_seed_and_index(small_config):
    idx = np.array([3, 11, 42])
    together = make_samples(small_config, idx)
    alone = make_samples(small_config, idx[::-1][:1])  # index 42 rendered alone, in another batch
    assert np.array_equal(together["windows"][2], alone["windows"][0])
    assert np.array_equal(together["seidel"][2], alone["seidel"][0])


def test_same_seed_gives_identical_files(tmp_path, small_config, written):
    out, _ = written
    generate(small_config, tmp_path, progress=False)
    for f in json.loads((out / "manifest.json").read_text())["files"]:
        assert sha256_of(tmp_path / f["name"]) == sha256_of(out / f["name"])
    assert (tmp_path / "manifest.json").read_bytes() == (out / "manifest.json").read_bytes()


def test_other_seed_gives_other_data(tmp_path):
    a = make_samples(DatasetConfig(n=10, seed=1), np.arange(3))
    b = make_samples(DatasetConfig(n=10, seed=2), np.arange(3))
    assert not np.array_equal(a["windows"], b["windows"])


def test_manifest_lists_every_shard_with_its_checksum(written, small_config):
    out, _ = written
    m = json.loads((out / "manifest.json").read_text())
    assert m["split_sizes"] == small_config.split_sizes() and m["seed"] == 7 and m["n"] == 60
    assert sum(f["n"] for f in m["files"]) == 60
    for f in m["files"]:
        assert sha256_of(out / f["name"]) == f["sha256"]
    assert load_split(out, "test", verify=True)["windows"].shape == (small_config.split_sizes()["test"], 32, 32)


def test_labels_are_consistent(written, small_config):
    out, _ = written
    d = load_split(out, "train")
    assert d["windows"].dtype == np.float32 and d["truth_xy"].dtype == np.float64
    assert np.array_equal(d["bias_xy"], d["cog_xy"] - d["truth_xy"])
    assert np.array_equal(d["cog_xy"], cog(d["windows"]))
    assert np.all(np.abs(d["truth_xy"] - 15.5) <= 5.0)
    assert np.all(np.abs(d["seidel"]) <= 4 * math.pi)
    assert np.all((d["snr_db"] >= 5) & (d["snr_db"] <= 30))
    # the photon counts realise the drawn SNR exactly (peak SNR definition of docs/noise.md)
    np.testing.assert_allclose(snr_db_of(d["signal_e"], d["peak_fraction"], 2.0, 3.0), d["snr_db"], atol=1e-9)
    # the noisy windows carry the signal: mean total = signal in window + background over the window
    expected = d["signal_e"] * d["energy_in_window"] + 2.0 * 32 * 32
    z = (d["windows"].sum(axis=(1, 2)) - expected) / np.sqrt(d["signal_e"] + 32 * 32 * (2.0 + 9.0))
    assert np.all(np.abs(z) < 5)


def test_cog_of_a_symmetric_window_is_its_centre():
    w = np.zeros((1, 8, 8))
    w[0, 2:6, 1:5] = 1.0
    np.testing.assert_allclose(cog(w), [[2.5, 3.5]], atol=1e-15)


@pytest.mark.parametrize("kwargs, field", [
    ({"n": 2}, "n"), ({"seed": -1}, "seed"), ({"snr_db_range": (30.0, 5.0)}, "snr_db_range"),
    ({"translation_px": 16.0}, "translation_px"), ({"split_fractions": (0.5, 0.5, 0.5)}, "split_fractions"),
    ({"seidel_range_rad": float("nan")}, "seidel_range_rad"), ({"read_noise_e": -1.0}, "read_noise_e"),
])
def test_bad_configuration_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        DatasetConfig(**kwargs)


def test_cli_writes_the_data_set_and_prints_the_summary(tmp_path, capsys):
    assert dataset_main(["--n", "12", "--seed", "3", "--out", str(tmp_path), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "CoG bias RMSE" in text and "energy in window" in text
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["n"] == 12 and summary["energy_in_window"]["max"] <= 1.0
