"""ONNX export of the network: parity with PyTorch, dynamic batch, embedded preprocessing, the net-notoken
signature and the command line (throughput: ``tests/benchmarks/test_onnx_throughput.py``)."""
from __future__ import annotations

import json

import numpy as np
import onnx  # noqa: F401  (a declared test dependency: its absence is an error, not a skip)
import onnxruntime  # noqa: F401
import pytest
import torch

from estimator.net.checkpoint import CHECKPOINT_FORMAT, save_checkpoint
from estimator.net.model import AberrationConditionedNet, NetConfig, Normalisation
from estimator.net.onnx_export import (
    ONNX_OPSET,
    OnnxPredictor,
    export_onnx,
    parity,
    parity_tolerance_px,
    random_inputs,
    spot_inputs,
    torch_bias,
)
from estimator.net.predict import NetPredictor
from simulator.cli import main

torch.set_num_threads(1)

TINY = NetConfig(conv_channels=(4, 4, 8, 8, 8, 8), head_widths=(16, 8))
# Non-default preprocessing, so that parity also proves the normalisation is in the graph; the bias scale
# makes the outputs of a randomly initialised network a few px, the size of the data set's CoG biases.
NORM = Normalisation(image_mean=0.12, image_std=0.21, seidel_scale_rad=4 * np.pi, bias_scale_px=40.0)


def _model(config: NetConfig = NetConfig(), seed: int = 0) -> AberrationConditionedNet:
    torch.manual_seed(seed)
    return AberrationConditionedNet(config, NORM).eval()


@pytest.fixture(scope="module")
def conditioned(tmp_path_factory):
    model = _model()
    return model, OnnxPredictor(export_onnx(model, tmp_path_factory.mktemp("onnx") / "net.onnx"))


@pytest.fixture(scope="module")
def spots():
    return spot_inputs(16, seed=5)


def test_onnx_matches_pytorch_on_random_and_spot_windows(conditioned, spots):
    """Paper-size network: |onnxruntime - PyTorch eval| <= 1e-5 px + 1e-5 max|bias| on 128 random windows
    and 16 data-set spot windows (SpotModel + shot and read noise), with biases of order 1 px so that the
    bound is not met trivially by tiny outputs."""
    model, predictor = conditioned
    for windows, priors in (random_inputs(128, np.random.default_rng(1)), spots):
        result = parity(model, predictor, windows, priors)
        assert 0.5 < result["max_abs_bias_px"] < 9.0  # so the bound is between 1.5e-5 and 1e-4 px
        assert result["tolerance_px"] == parity_tolerance_px(result["max_abs_bias_px"])
        assert result["max_abs_diff_px"] <= result["tolerance_px"] and result["ok"]


def test_batch_axis_is_dynamic(conditioned, spots):
    """One window at a time and all 16 at once give the same bias to float32 rounding (1e-6 px), and
    the single-window runs also match PyTorch within the parity bound."""
    model, predictor = conditioned
    windows, priors = spots
    together = predictor.predict_bias(windows, priors)
    one_by_one = np.concatenate([predictor.predict_bias(windows[k:k + 1], priors[k:k + 1]) for k in range(16)])
    np.testing.assert_allclose(one_by_one, together, atol=1e-6, rtol=0)
    reference = torch_bias(model, windows[:1], priors[:1])
    assert np.max(np.abs(one_by_one[:1] - reference)) <= parity_tolerance_px(np.max(np.abs(reference)))


def test_export_holds_the_preprocessing(conditioned, spots):
    """The graph takes raw photo-electrons: scaling a window by 37 leaves the bias unchanged (peak
    normalisation inside, 1e-5 px), the priors change it (condition token), and the metadata carries the
    architecture, the normalisation and the opset."""
    model, predictor = conditioned
    windows, priors = spots
    base = predictor.predict_bias(windows, priors)
    np.testing.assert_allclose(predictor.predict_bias(37.0 * windows, priors), base, atol=1e-5, rtol=0)
    assert np.max(np.abs(predictor.predict_bias(windows, priors[::-1].copy()) - base)) > 1e-3
    meta = predictor.metadata
    assert NetConfig.from_dict(json.loads(meta["net_config"])) == model.config
    assert json.loads(meta["normalisation"]) == pytest.approx(model.normalisation.to_dict(), rel=1e-7)
    assert int(meta["opset"]) == ONNX_OPSET and predictor.condition is True


def test_notoken_export_keeps_the_priors_input_and_ignores_it(tmp_path, spots):
    """net-notoken: same inputs (windows, priors); the output is bit-identical for any priors and
    matches PyTorch within the parity bound."""
    model = _model(NetConfig(condition=False), seed=2)
    predictor = OnnxPredictor(export_onnx(model, tmp_path / "notoken.onnx"))
    assert [i.name for i in predictor.session.get_inputs()] == ["windows", "priors"]
    assert predictor.condition is False
    windows, priors = spots
    bias = predictor.predict_bias(windows, priors)
    np.testing.assert_array_equal(predictor.predict_bias(windows, np.zeros_like(priors)), bias)
    assert parity(model, predictor, windows, priors)["ok"]


def test_cli_export_onnx_reproduces_the_checkpoint(tmp_path, capsys, spots):
    """`doublespot export-onnx` on a checkpoint: exit 0, and the ONNX file's positions cog - bias match
    NetPredictor's within the parity bound (float64 subtraction on frame coordinates ~1e3 px)."""
    model = _model(TINY, seed=3)
    checkpoint = tmp_path / "best.pt"
    save_checkpoint({"format": CHECKPOINT_FORMAT, "model": model.state_dict(), "net_config": TINY.to_dict(),
                     "normalisation": NORM.to_dict(), "manifest_hash": "0" * 64, "epoch": 4}, checkpoint)
    out = tmp_path / "model.onnx"
    assert main(["export-onnx", "--checkpoint", str(checkpoint), "--out", str(out), "--check-windows", "32"]) == 0
    assert "parity on 32 random windows" in capsys.readouterr().out
    windows, priors = spots
    cog = np.full((16, 2), 1024.25)
    onnx_xy = OnnxPredictor(out)(windows, priors, cog)
    torch_xy = NetPredictor(checkpoint)(windows, priors, cog)
    assert np.max(np.abs(onnx_xy - torch_xy)) <= parity_tolerance_px(np.max(np.abs(cog - torch_xy)))
    assert OnnxPredictor(out).metadata["epoch"] == "4"


def test_bad_arguments_raise_value_errors(conditioned, tmp_path):
    model, predictor = conditioned
    with pytest.raises(ValueError, match="opset = 16"):
        export_onnx(model, tmp_path / "x.onnx", opset=16)
    with pytest.raises(ValueError, match="windows shape"):
        predictor.predict_bias(np.zeros((2, 31, 32)), np.zeros((2, 5)))
    with pytest.raises(ValueError, match="priors shape"):
        predictor.predict_bias(np.zeros((2, 32, 32)), np.zeros((2, 4)))
    with pytest.raises(ValueError, match="path"):
        OnnxPredictor(tmp_path / "missing.onnx")

