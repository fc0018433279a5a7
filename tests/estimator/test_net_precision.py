"""``precision="bfloat16"`` of the networks: refused where it is not native, close to float32 where it is."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

import estimator  # noqa: E402
from estimator.net import predict  # noqa: E402
from estimator.net.estimator import CHECKPOINT_DIR  # noqa: E402

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"


def _fixture(name: str) -> dict:
    pins = json.loads((FIXTURES / "pinned-accuracy.json").read_text())
    with np.load(FIXTURES / pins["fixtures"][pins["estimators"][name]["fixture"]]) as f:
        return {k: f[k] for k in f.files}


def test_unknown_precision_is_refused_naming_the_choices():
    with pytest.raises(ValueError, match="precision = 'float16': must be one of float32, bfloat16"):
        estimator.get("net", precision="float16")


def test_bfloat16_is_refused_without_native_support(monkeypatch):
    monkeypatch.setattr(predict, "native_bfloat16", lambda device: False)
    with pytest.raises(ValueError, match="no native bfloat16.*use 'float32'"):
        estimator.get("net", precision="bfloat16")


@pytest.mark.skipif(not predict.native_bfloat16(predict.torch.device("cpu")), reason="no native bfloat16 on this CPU")
@pytest.mark.parametrize("name", ["net", "net-paper"])
def test_bfloat16_positions_stay_close_to_float32(name):
    data = _fixture(name)
    path = CHECKPOINT_DIR / f"{name}.pt"
    runs = {p: estimator.get(name, checkpoint=path, precision=p).estimate(
        data["windows"], data["seidel"], azimuth_rad=data.get("azimuth_rad")) for p in ("float32", "bfloat16")}
    a, b = runs["float32"], runs["bfloat16"]
    assert not np.array_equal(a.xy, b.xy)                       # it did run in another arithmetic
    assert np.abs(a.xy - b.xy).max() < 0.25                     # px: 8 significant bits of a few-px offset
    rmse = {p: float(np.sqrt(np.mean(((r.xy - data["truth_xy"]) ** 2).sum(axis=1)))) for p, r in runs.items()}
    assert abs(rmse["bfloat16"] / rmse["float32"] - 1) < 0.02
    np.testing.assert_array_equal(a.flags, b.flags)
    if a.sigma_xy is not None:
        assert np.all(np.abs(np.log(b.sigma_xy / a.sigma_xy)) < 0.1)


def _tiny_data(root: Path) -> Path:
    from simulator.dataset.config import DatasetConfig
    from simulator.dataset.generate import generate

    config = DatasetConfig(n=80, seed=5, snr_db_range=(20.0, 40.0), background_e_range=(0.0, 20.0),
                           read_noise_e_range=(0.0, 5.0), random_azimuth=True, seidel_range_rad=math.pi,
                           shard_size=40)
    generate(config, root / "data", progress=False)
    return root / "data"


def _tiny_config(data: Path, out: Path, precision: str):
    from estimator.net.model import NetConfig
    from estimator.net.train import TrainConfig

    net = NetConfig(conv_channels=(4, 4, 8, 8, 8, 8), head_widths=(16, 8), design="robust", conv_dropout=0.0,
                    head_dropout=0.0)
    return TrainConfig(data_dir=str(data), out_dir=str(out), net=net, epochs=1, batch_size=16, lr=3e-3,
                       warmup_epochs=0.0, threads=1, progress=False, condition_noise=0.0, precision=precision)


def test_training_precision_is_checked_by_name(tmp_path):
    with pytest.raises(ValueError, match="TrainConfig.precision"):
        _tiny_config(tmp_path / "data", tmp_path / "run", "float16")


def test_bfloat16_training_is_refused_without_native_support_before_any_data_is_read(tmp_path, monkeypatch):
    from estimator.net import train

    monkeypatch.setattr(predict, "native_bfloat16", lambda device: False)
    with pytest.raises(ValueError, match="TrainConfig.precision.*no native bfloat16"):
        train.train(_tiny_config(tmp_path / "no-such-data", tmp_path / "run", "bfloat16"))
    assert not (tmp_path / "run").exists()


@pytest.mark.skipif(not predict.native_bfloat16(predict.torch.device("cpu")), reason="no native bfloat16 on this CPU")
def test_bfloat16_training_runs_in_bfloat16_and_writes_a_float32_checkpoint(tmp_path):
    import torch

    from estimator.net.checkpoint import load_checkpoint
    from estimator.net.train import train

    data = _tiny_data(tmp_path)
    states = {}
    for precision in ("float32", "bfloat16"):
        train(_tiny_config(data, tmp_path / precision, precision))
        states[precision] = load_checkpoint(tmp_path / precision / "last.pt")
        log = [json.loads(line) for line in (tmp_path / precision / "train_log.jsonl").read_text().splitlines()]
        assert log[0]["config"]["precision"] == precision
    a, b = states["float32"]["model"], states["bfloat16"]["model"]
    assert all(v.dtype == torch.float32 for v in b.values() if v.is_floating_point())
    # same seed, data and order: only the forward arithmetic differs, and it changed the steps
    assert any(not torch.equal(a[k], b[k]) for k in a)
    assert math.isfinite(states["bfloat16"]["history"][-1]["val_nll"])
    predictor = predict.NetPredictor(tmp_path / "bfloat16" / "best.pt")
    assert predictor.precision == "float32"
