"""Fine-tuning with ``--init``: the run starts from the given weights and normalisation, records the
checkpoint's sha256, and refuses a missing or mismatched checkpoint clearly."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from estimator.net.checkpoint import CHECKPOINT_FORMAT, load_checkpoint, save_checkpoint
from estimator.net.data import load_split
from estimator.net.model import AberrationConditionedNet, NetConfig, Normalisation
from estimator.net.train import LOG, TrainConfig, rmse_px, train
from simulator.cli import main
from simulator.dataset.manifest import write_manifest

torch.set_num_threads(1)

TINY = NetConfig(conv_channels=(4, 4, 8, 8, 8, 8), head_widths=(16, 8))
#: Far from anything fit_normalisation would give on the data below, so its origin is unambiguous.
INIT_NORMALISATION = Normalisation(image_mean=0.3, image_std=0.7, seidel_scale_rad=9.0, bias_scale_px=0.25)


def _write_dataset(folder: Path, sizes: dict[str, int], seed: int = 3) -> Path:
    """Poisson Gaussian spots with a bias that follows S5, in the shard layout (one shard per split)."""
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    offset = 0
    col = np.arange(32.0)
    for split, n in sizes.items():
        seidel = rng.uniform(-4 * np.pi, 4 * np.pi, size=(n, 5))
        centre = 15.5 + rng.uniform(-2.0, 2.0, size=(n, 2))
        g = np.exp(-0.5 * ((col[None, None, :] - centre[:, :, None]) / 1.6) ** 2)
        windows = rng.poisson(5e3 * g[:, 1, :, None] * g[:, 0, None, :] / (2 * np.pi * 1.6**2) + 2.0)
        bias = np.stack([0.2 * seidel[:, 4], 0.05 * seidel[:, 1]], axis=1)
        np.savez(folder / f"{split}-000.npz", windows=windows.astype(np.float32), seidel=seidel, bias_xy=bias,
                 index=np.arange(offset, offset + n, dtype=np.int64))
        offset += n
    write_manifest(folder, {"seed": seed, "sizes": sizes})  # lists the shards with their sha256
    return folder


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return _write_dataset(tmp_path_factory.mktemp("data"), {"train": 32, "val": 24, "test": 8})


@pytest.fixture(scope="module")
def init_checkpoint(tmp_path_factory) -> Path:
    """A checkpoint with seeded random weights and :data:`INIT_NORMALISATION` (what a release holds)."""
    torch.manual_seed(123)
    model = AberrationConditionedNet(TINY, INIT_NORMALISATION)
    path = tmp_path_factory.mktemp("init") / "net.pt"
    save_checkpoint({"format": CHECKPOINT_FORMAT, "model": model.state_dict(), "net_config": TINY.to_dict(),
                     "normalisation": INIT_NORMALISATION.to_dict(), "manifest_hash": "0" * 64}, path)
    return path


def _config(data: Path, out: Path, **extra) -> TrainConfig:
    values = dict(data_dir=str(data), out_dir=str(out), net=TINY, epochs=1, batch_size=16, lr=1e-3,
                  warmup_epochs=0.0, threads=1, progress=False, seed=5)
    values.update(extra)
    return TrainConfig(**values)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_init_run_starts_from_the_given_weights_and_normalisation(dataset, init_checkpoint, tmp_path):
    train(_config(dataset, tmp_path / "ft", init_checkpoint=str(init_checkpoint)))
    start = json.loads((tmp_path / "ft" / LOG).read_text().splitlines()[0])
    init_model = AberrationConditionedNet(TINY, INIT_NORMALISATION)
    init_model.load_state_dict(load_checkpoint(init_checkpoint)["model"])
    init_model = init_model.to(memory_format=torch.channels_last)   # the layout training runs in on the CPU
    # The run's first forward pass (validation RMSE before any step) is the init model's, bit for bit.
    assert start["init_val_rmse_px"] == rmse_px(init_model, load_split(dataset, "val"))
    assert start["normalisation"] == INIT_NORMALISATION.to_dict()
    state = load_checkpoint(tmp_path / "ft" / "last.pt")
    assert state["normalisation"] == INIT_NORMALISATION.to_dict()
    # A run from scratch with the same seed starts elsewhere: the init weights were really loaded.
    train(_config(dataset, tmp_path / "scratch"))
    scratch = load_checkpoint(tmp_path / "scratch" / "last.pt")
    assert scratch["normalisation"] != INIT_NORMALISATION.to_dict()
    # Fresh optimizer and schedule: one epoch of 2 steps from step 0, as in the run from scratch.
    assert state["scheduler"]["last_epoch"] == scratch["scheduler"]["last_epoch"] == 2


def test_init_checkpoint_path_and_sha256_are_recorded(dataset, init_checkpoint, tmp_path):
    digest = _sha256(init_checkpoint)
    assert main(["train", "--data", str(dataset), "--out", str(tmp_path / "run"), "--epochs", "1", "--batch", "16",
                 "--threads", "1", "--no-progress", "--init", str(init_checkpoint)]) != 0  # TINY != the CLI's net
    train(_config(dataset, tmp_path / "run", init_checkpoint=str(init_checkpoint)))
    start = json.loads((tmp_path / "run" / LOG).read_text().splitlines()[0])
    assert start["init_checkpoint"] == str(init_checkpoint) and start["init_sha256"] == digest
    assert start["config"]["init_sha256"] == digest
    for name in ("last.pt", "best.pt"):
        stored = load_checkpoint(tmp_path / "run" / name)["train_config"]
        assert stored["init_checkpoint"] == str(init_checkpoint) and stored["init_sha256"] == digest


def test_missing_or_mismatched_init_checkpoint_is_a_clear_error(dataset, init_checkpoint, tmp_path, capsys):
    missing = tmp_path / "nowhere.pt"
    with pytest.raises(ValueError, match=r"init_checkpoint = .*nowhere\.pt.*no such file"):
        train(_config(dataset, tmp_path / "a", init_checkpoint=str(missing)))
    assert main(["train", "--data", str(dataset), "--out", str(tmp_path / "b"), "--init", str(missing),
                 "--no-progress"]) == 2
    assert "no such file" in capsys.readouterr().err
    with pytest.raises(ValueError, match="init_sha256"):
        train(_config(dataset, tmp_path / "c", init_checkpoint=str(init_checkpoint), init_sha256="ab" * 32))
    with pytest.raises(ValueError, match="TrainConfig.net"):
        train(_config(dataset, tmp_path / "d", init_checkpoint=str(init_checkpoint), net=NetConfig()))
    assert not (tmp_path / "a").exists() and not (tmp_path / "d").exists()


def test_end_record_says_whether_the_run_beat_its_init_weights(dataset, init_checkpoint, tmp_path):
    result = train(_config(dataset, tmp_path / "ft", init_checkpoint=str(init_checkpoint), epochs=2))
    lines = [json.loads(line) for line in (tmp_path / "ft" / LOG).read_text().splitlines()]
    start, end = lines[0], lines[-1]
    assert end["event"] == "end" and end["init_val_rmse_px"] == start["init_val_rmse_px"] == result.init_val_rmse_px
    assert end["improved_on_init"] is result.improved_on_init
    assert result.improved_on_init == (result.best_val_rmse_px < result.init_val_rmse_px)
    # kept through a resume, so the comparison survives an interrupted fine-tuning run
    state = load_checkpoint(tmp_path / "ft" / "last.pt")
    assert state["init_val_rmse_px"] == start["init_val_rmse_px"]
    scratch = train(_config(dataset, tmp_path / "scratch"))
    assert scratch.init_val_rmse_px is None and scratch.improved_on_init is None
    assert "improved_on_init" not in json.loads((tmp_path / "scratch" / LOG).read_text().splitlines()[-1])


def test_fine_tuning_may_change_the_dropout_rates_but_nothing_else(dataset, init_checkpoint, tmp_path):
    from dataclasses import replace

    no_dropout = replace(TINY, conv_dropout=0.0, attention_dropout=0.0, head_dropout=0.0)
    train(_config(dataset, tmp_path / "ft", net=no_dropout, init_checkpoint=str(init_checkpoint)))
    state = load_checkpoint(tmp_path / "ft" / "best.pt")
    assert state["net_config"]["conv_dropout"] == 0.0 and state["net_config"]["head_dropout"] == 0.0
    # same weights layout as the init checkpoint: the tensors' names and shapes are unchanged
    init = load_checkpoint(init_checkpoint)["model"]
    assert {k: v.shape for k, v in state["model"].items()} == {k: v.shape for k, v in init.items()}
    with pytest.raises(ValueError, match="TrainConfig.net"):
        train(_config(dataset, tmp_path / "wider", net=replace(TINY, head_widths=(32, 8)),
                      init_checkpoint=str(init_checkpoint)))


class _Stop(Exception):
    """Raised by the stand-in of ``train`` once it has seen the configuration."""


def test_no_dropout_flag_sets_every_rate_to_zero(monkeypatch, tmp_path):
    seen = {}

    def record(config, resume=False, overwrite=False):
        seen["config"] = config
        raise _Stop

    monkeypatch.setattr("estimator.net.train.train", record)
    with pytest.raises(_Stop):
        main(["train", "--data", str(tmp_path), "--out", str(tmp_path / "o"), "--no-dropout", "--no-progress"])
    net = seen["config"].net
    assert (net.conv_dropout, net.attention_dropout, net.head_dropout) == (0.0, 0.0, 0.0) and net.condition
