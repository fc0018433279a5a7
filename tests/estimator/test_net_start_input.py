"""The robust network's start input (``NetConfig.start_input``): the features, the widened ``--init`` and the
ONNX path."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from estimator.net.checkpoint import save_checkpoint
from estimator.net.inputs import prepare
from estimator.net.model import (
    N_CONDITION_ROBUST,
    N_START,
    START_SCALE_PX,
    WINDOW_PX,
    AberrationConditionedNet,
    NetConfig,
    Normalisation,
    condition_width,
)
from estimator.net.predict import NetPredictor
from estimator.net.train import widened_state

torch.set_num_threads(1)

TINY = NetConfig(conv_channels=(4, 4, 8, 8, 8, 8), head_widths=(16, 8), design="robust", conv_dropout=0.0,
                 head_dropout=0.0)
NORM = Normalisation(image_mean=0.02, image_std=0.15, seidel_scale_rad=4 * np.pi, bias_scale_px=1.0)


def _windows(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    windows = rng.poisson(4.0, (n, WINDOW_PX, WINDOW_PX)).astype(np.float64)
    for k in range(n):
        r, c = rng.integers(6, 24, 2)
        windows[k, r:r + 3, c:c + 3] += 400.0
    return windows, rng.uniform(-3, 3, (n, 5))


def test_start_features_are_the_start_offset_from_the_centre_in_units_of_the_scale():
    windows, priors = _windows(6)
    phi = np.linspace(0, 2, 6)
    plain = prepare(windows, priors, phi, 1.5)
    with_start = prepare(windows, priors, phi, 1.5, start_input=True)
    assert with_start.condition.shape == (6, N_CONDITION_ROBUST + N_START)
    np.testing.assert_array_equal(with_start.condition[:, :N_CONDITION_ROBUST], plain.condition)
    expected = (plain.start_xy - (WINDOW_PX - 1) / 2.0) / START_SCALE_PX
    np.testing.assert_allclose(with_start.condition[:, N_CONDITION_ROBUST:], expected, rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(with_start.start_xy, plain.start_xy)


def test_condition_width_and_config_checks():
    assert condition_width(NetConfig()) == 5
    assert condition_width(TINY) == N_CONDITION_ROBUST
    assert condition_width(NetConfig(design="robust", start_input=True)) == N_CONDITION_ROBUST + N_START
    with pytest.raises(ValueError, match="start_input"):
        NetConfig(start_input=True)                # the paper design has no start
    assert "start_input" not in TINY.to_dict()     # checkpoints without the field keep their net_config
    wide = NetConfig(**{**TINY.to_dict(), "start_input": True})
    assert NetConfig.from_dict(wide.to_dict()) == wide


def test_widened_init_computes_what_the_checkpoint_did():
    torch.manual_seed(0)
    narrow = AberrationConditionedNet(TINY, NORM).eval()
    wide = AberrationConditionedNet(NetConfig(**{**TINY.to_dict(), "start_input": True}), NORM).eval()
    wide.load_state_dict(widened_state(narrow.state_dict(), wide))
    windows, priors = _windows(5, seed=1)
    a = prepare(windows, priors, np.zeros(5), 1.5)
    b = prepare(windows, priors, np.zeros(5), 1.5, start_input=True)
    with torch.no_grad():
        out_a = narrow(torch.from_numpy(a.windows), torch.from_numpy(a.condition))
        out_b = wide(torch.from_numpy(b.windows), torch.from_numpy(b.condition))
    torch.testing.assert_close(out_a, out_b, rtol=0, atol=0)
    # Once its new columns move, the start does change the output (random weights: a constant column would
    # add the same value to every channel of the token, which the encoder's layer norm removes).
    with torch.no_grad():
        wide.level_projection.weight[:, -N_START:] = torch.randn(wide.level_projection.weight.shape[0], N_START,
                                                                 generator=torch.Generator().manual_seed(5))
        moved = wide(torch.from_numpy(b.windows), torch.from_numpy(b.condition))
    assert not torch.allclose(moved, out_b)


def test_widened_state_refuses_other_shape_changes():
    narrow = AberrationConditionedNet(TINY, NORM)
    other = AberrationConditionedNet(NetConfig(**{**TINY.to_dict(), "head_widths": (16, 4)}), NORM)
    with pytest.raises(ValueError, match="head"):
        widened_state(narrow.state_dict(), other)


def _checkpoint(tmp_path, config: NetConfig) -> str:
    torch.manual_seed(2)
    net = AberrationConditionedNet(config, NORM)
    width = condition_width(config)
    path = tmp_path / "net.pt"
    save_checkpoint({
        "format": 1, "model": net.state_dict(), "net_config": config.to_dict(), "normalisation": NORM.to_dict(),
        "train_config": {}, "manifest_hash": "0" * 64, "epoch": 0, "best_val_rmse_px": 1.0,
        "input_range": {"condition_min": [-20.0] * width, "condition_max": [20.0] * width},
        "optics": {"pixels_per_lambda_f_over_d": 1.5},
    }, path)
    return str(path)


def test_predictor_and_onnx_feed_the_start_to_a_start_input_network(tmp_path):
    from estimator.net.onnx_export import OnnxPredictor, export_checkpoint, robust_parity

    config = NetConfig(**{**TINY.to_dict(), "start_input": True})
    path = _checkpoint(tmp_path, config)
    predictor = NetPredictor(path)
    windows, priors = _windows(16, seed=4)
    xy, sigma, flags = predictor.predict(windows, priors, 0.3)
    assert xy.shape == (16, 2) and np.isfinite(sigma).all()
    onnx_path = export_checkpoint(path, tmp_path / "net.onnx")
    runner = OnnxPredictor(onnx_path)
    assert runner.start_input
    check = robust_parity(predictor.model, runner, windows, priors, 0.3)
    assert check["ok"], check
