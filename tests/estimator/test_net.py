"""The aberration-conditioned network: size, preprocessing, conditioning, training, resume, inference."""
from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from stat_checks import check_mean, check_sd

from estimator.net.checkpoint import load_checkpoint, model_from_checkpoint
from estimator.net.data import fit_normalisation, load_split, manifest_hash
from estimator.net.model import AberrationConditionedNet, NetConfig, Normalisation
from estimator.net.predict import NetPredictor
from estimator.net.size import PAPER_GFLOPS, PAPER_PARAMETERS, model_size
from estimator.net.train import TrainConfig, bias_loss, lr_factor, perturb_condition, train
from simulator.cli import main
from simulator.dataset.manifest import write_manifest

torch.set_num_threads(1)

TINY = NetConfig(conv_channels=(4, 4, 8, 8, 8, 8), head_widths=(16, 8))


def _spots(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Gaussian spots whose centre is displaced from the truth by an amount set by S5 and S2, as tilt
    and coma move a real spot, so that the CoG bias depends on the Seidel prior."""
    seidel = rng.uniform(-4 * np.pi, 4 * np.pi, size=(n, 5))
    truth = 15.5 + rng.uniform(-3.0, 3.0, size=(n, 2))
    centre = truth + np.stack([0.2 * seidel[:, 4] + 0.05 * seidel[:, 1], 0.05 * seidel[:, 1]], axis=1)
    col = np.arange(32.0)
    gx = np.exp(-0.5 * ((col[None, :] - centre[:, :1]) / 1.6) ** 2)
    gy = np.exp(-0.5 * ((col[None, :] - centre[:, 1:]) / 1.6) ** 2)
    signal = rng.uniform(2e3, 2e4, size=n)
    mean = signal[:, None, None] * gy[:, :, None] * gx[:, None, :] / (2 * np.pi * 1.6**2) + 2.0
    windows = rng.poisson(mean).astype(np.float32)
    total = windows.sum(axis=(1, 2), dtype=np.float64)
    cog = np.stack([(windows * col[None, None, :]).sum(axis=(1, 2)) / total,
                    (windows * col[None, :, None]).sum(axis=(1, 2)) / total], axis=1)
    return {"windows": windows, "truth_xy": truth, "seidel": seidel, "snr_db": np.full(n, 20.0),
            "signal_e": signal, "background_e": np.full(n, 2.0), "read_noise_e": np.zeros(n), "cog_xy": cog,
            "bias_xy": cog - truth, "energy_in_window": np.ones(n), "index": np.arange(n, dtype=np.int64)}


def _write_dataset(folder: Path, sizes: dict[str, list[int]], seed: int = 7) -> Path:
    """A data set in the shared shard format: ``manifest.json`` + ``{split}-{k:03d}.npz``."""
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    offset = 0
    for split, shard_sizes in sizes.items():
        for k, n in enumerate(shard_sizes):
            arrays = _spots(n, rng)
            arrays["index"] = arrays["index"] + offset
            offset += n
            np.savez(folder / f"{split}-{k:03d}.npz", **arrays)
    write_manifest(folder, {"seed": seed, "sizes": sizes})  # lists the shards with their sha256
    return folder


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return _write_dataset(tmp_path_factory.mktemp("data"), {"train": [40, 24], "val": [32], "test": [16]})


def _tiny_config(data: Path, out: Path, **overrides) -> TrainConfig:
    values = dict(data_dir=str(data), out_dir=str(out), net=TINY, epochs=2, batch_size=16, lr=3e-3,
                  warmup_epochs=0.5, threads=1, progress=False)
    values.update(overrides)
    return TrainConfig(**values)


def test_model_size_matches_paper_within_10_percent():
    size = model_size(AberrationConditionedNet())
    assert abs(size.parameters / PAPER_PARAMETERS - 1) < 0.10
    assert abs(size.flops / (PAPER_GFLOPS * 1e9) - 1) < 0.10
    assert size.multiply_adds == size.flops // 2


def test_flop_count_equals_closed_form_multiply_adds():
    """The counter's FLOPs are 2 x (conv + linear + attention) multiply-adds of the default network."""
    cfg, macs, side, cin = NetConfig(), 0, 32, 1
    for c, s in zip(cfg.conv_channels, cfg.conv_strides):
        side //= s
        macs += 9 * cin * c * side * side
        cin = c
    d, tokens = cfg.token_width, side * side + 1
    macs += 5 * d + tokens * (4 * d * d + 2 * d * cfg.feedforward) + 2 * tokens * tokens * d
    fan_in = (tokens - 1) * d
    for w in cfg.head_widths + (2,):
        macs += fan_in * w
        fan_in = w
    assert model_size(AberrationConditionedNet()).flops == 2 * macs


def test_forward_is_per_window_and_scale_invariant():
    """Eval-mode output: (B, 2) float32; a window's bias does not depend on its batch neighbours nor on
    the intensity scale (peak normalisation), to 1e-5 px."""
    torch.manual_seed(0)
    model = AberrationConditionedNet().eval()
    windows = torch.rand(4, 32, 32) * 100
    seidel = torch.randn(4, 5)
    with torch.no_grad():
        out = model(windows, seidel)
        alone = model(windows[2:3], seidel[2:3])
        scaled = model(windows * 37.0, seidel)
    assert out.shape == (4, 2) and out.dtype == torch.float32
    torch.testing.assert_close(alone, out[2:3], atol=1e-5, rtol=0)
    torch.testing.assert_close(scaled, out, atol=1e-5, rtol=0)


def test_notoken_variant_ignores_priors_and_conditioned_one_uses_them():
    torch.manual_seed(1)
    windows, s1, s2 = torch.rand(3, 32, 32), torch.randn(3, 5), torch.randn(3, 5)
    with torch.no_grad():
        plain = AberrationConditionedNet(NetConfig(condition=False)).eval()
        assert torch.equal(plain(windows, s1), plain(windows, s2))
        assert torch.equal(plain(windows, s1), plain(windows, None))
        conditioned = AberrationConditionedNet().eval()
        assert (conditioned(windows, s1) - conditioned(windows, s2)).abs().max() > 1e-6


def test_condition_noise_has_relative_std_gamma():
    """S (1 + gamma eps): the relative perturbation is normal with mean 0 and sd gamma (n = 2e5; each check
    at a false-failure probability of 1e-4: the sd to about +-0.6 %)."""
    seidel = torch.full((40000, 5), 2.0, dtype=torch.float64)
    noisy = perturb_condition(seidel, 0.05, torch.Generator().manual_seed(3))
    rel = noisy / seidel - 1
    check_mean(rel.numpy().reshape(-1), 0.0, sd=0.05, p_false=1e-4)
    check_sd(rel.numpy().reshape(-1), 0.05, mean=0.0, p_false=1e-4)


def test_lr_factor_warms_up_then_anneals_to_final_ratio():
    assert lr_factor(0, 10, 100, 0.01) == pytest.approx(0.1)
    assert lr_factor(9, 10, 100, 0.01) == pytest.approx(1.0)
    assert lr_factor(55, 10, 100, 0.01) == pytest.approx(0.01 + 0.99 * 0.5)
    assert lr_factor(100, 10, 100, 0.01) == pytest.approx(0.01)


def test_load_split_concatenates_shards_and_limits(dataset):
    full = load_split(dataset, "train")
    assert len(full) == 64 and torch.equal(full.index, torch.arange(64))
    part = load_split(dataset, "train", limit=50)
    assert len(part) == 50 and torch.equal(part.windows, full.windows[:50])
    with pytest.raises(ValueError, match="data_dir"):
        load_split(dataset / "missing", "train")
    with pytest.raises(ValueError, match="split"):
        load_split(dataset, "holdout")


def test_fit_normalisation_matches_numpy(dataset):
    data = load_split(dataset, "train")
    norm = fit_normalisation(data)
    w = data.windows.numpy().astype(np.float64)
    x = w / w.max(axis=(1, 2), keepdims=True)
    assert norm.image_mean == pytest.approx(x.mean(), rel=1e-12)
    assert norm.image_std == pytest.approx(x.std(), rel=1e-9)
    assert norm.bias_scale_px == pytest.approx(np.sqrt(np.mean(data.bias_px.numpy().astype(np.float64) ** 2)),
                                               rel=1e-9)
    assert norm.seidel_scale_rad == pytest.approx(4 * np.pi)


def test_loss_decreases_on_a_fixed_batch(dataset):
    """Ten AdamW steps on one batch of 32 (default architecture, dropout off) halve the eq.-5 loss."""
    data = load_split(dataset, "train", limit=32)
    torch.manual_seed(0)
    cfg = NetConfig(conv_dropout=0.0, head_dropout=0.0)
    model = AberrationConditionedNet(cfg, fit_normalisation(data)).train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=1e-4)
    losses = []
    for _ in range(10):
        loss = bias_loss(model(data.windows, data.seidel), data.bias_px, model.bias_scale_px)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert all(math.isfinite(v) for v in losses)
    assert losses[-1] < 0.5 * losses[0]


def test_resume_continues_bit_exactly(dataset, tmp_path):
    """1 epoch, stop (wall-time budget), resume 1 epoch == 2 epochs uninterrupted: identical weights,
    optimizer state and validation RMSE."""
    whole = train(_tiny_config(dataset, tmp_path / "whole"))
    first = train(_tiny_config(dataset, tmp_path / "split", max_minutes=1e-9))
    assert (first.stop_reason, first.epochs_done) == ("time", 1)
    resumed = train(_tiny_config(dataset, tmp_path / "split"), resume=True)
    assert resumed.epochs_done == 2 and whole.epochs_done == 2
    a, b = load_checkpoint(tmp_path / "whole" / "last.pt"), load_checkpoint(tmp_path / "split" / "last.pt")
    assert a["epoch"] == b["epoch"] == 1
    for key in a["model"]:
        assert torch.equal(a["model"][key], b["model"][key]), key
    for (ka, va), (kb, vb) in zip(a["optimizer"]["state"].items(), b["optimizer"]["state"].items()):
        assert torch.equal(va["exp_avg"], vb["exp_avg"]) and torch.equal(va["exp_avg_sq"], vb["exp_avg_sq"])
    assert a["history"][-1]["val_rmse_px"] == b["history"][-1]["val_rmse_px"]
    events = [json.loads(line)["event"] for line in (tmp_path / "split" / "train_log.jsonl").read_text().splitlines()]
    assert events == ["start", "epoch", "end", "resume", "epoch", "end"]


def test_checkpoint_records_config_hash_and_normalisation(dataset, tmp_path):
    train(_tiny_config(dataset, tmp_path / "run", epochs=1))
    state = load_checkpoint(tmp_path / "run" / "best.pt")
    assert state["manifest_hash"] == hashlib.sha256((dataset / "manifest.json").read_bytes()).hexdigest()
    assert state["manifest_hash"] == manifest_hash(dataset)
    assert TrainConfig.from_dict(state["train_config"]) == _tiny_config(dataset, tmp_path / "run", epochs=1)
    assert Normalisation(**state["normalisation"]) == fit_normalisation(load_split(dataset, "train"))
    buffers = model_from_checkpoint(state).normalisation.to_dict()
    for name, value in state["normalisation"].items():
        assert buffers[name] == pytest.approx(value, rel=1e-7), name  # the buffers are float32
    assert {"optimizer", "scheduler", "rng", "epoch"} <= state.keys()


def test_predictor_is_deterministic_and_subtracts_bias_in_float64(dataset, tmp_path):
    """Eval mode: repeated calls are bit-identical; batching changes < 1e-6 px; cog - bias in float64."""
    train(_tiny_config(dataset, tmp_path / "run", epochs=1))
    data = np.load(dataset / "test-000.npz")
    predictor = NetPredictor(tmp_path / "run" / "best.pt", batch_size=5)
    bias = predictor.predict_bias(data["windows"], data["seidel"])
    assert bias.dtype == np.float64 and bias.shape == (16, 2)
    np.testing.assert_array_equal(bias, predictor.predict_bias(data["windows"], data["seidel"]))
    # another batching changes only float32 rounding
    other = NetPredictor(tmp_path / "run" / "best.pt", batch_size=1024)
    np.testing.assert_allclose(other.predict_bias(data["windows"], data["seidel"]), bias, atol=1e-6, rtol=0)
    cog_frame = data["cog_xy"] + 1000.25
    np.testing.assert_array_equal(predictor(data["windows"], data["seidel"], cog_frame), cog_frame - bias)
    with pytest.raises(ValueError, match="priors"):
        predictor.predict_bias(data["windows"], data["seidel"][:, :4])


def test_train_config_rejects_bad_values(dataset, tmp_path):
    with pytest.raises(ValueError, match="TrainConfig.batch_size = 0"):
        _tiny_config(dataset, tmp_path, batch_size=0)
    with pytest.raises(ValueError, match="NetConfig.heads"):
        NetConfig(heads=3)


def test_cli_train_writes_run_folder_and_model_info_prints_size(dataset, tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["train", "--data", str(dataset), "--out", str(out), "--epochs", "1", "--batch", "16",
                 "--limit", "16", "--threads", "1", "--no-progress", "--no-condition"]) == 0
    assert {"last.pt", "best.pt", "train_log.jsonl", "curves.png"} <= {p.name for p in out.iterdir()}
    start = json.loads((out / "train_log.jsonl").read_text().splitlines()[0])
    assert start["device"] == "cpu" and start["torch"] == torch.__version__ and start["threads"] == 1
    assert load_checkpoint(out / "last.pt")["net_config"]["condition"] is False
    capsys.readouterr()
    assert main(["model-info"]) == 0
    text = capsys.readouterr().out
    assert "2,242,082" in text and "116,849,344" in text and "58,424,672" in text
