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


def test_init_without_the_condition_token_keeps_every_other_weight():
    """``--no-condition`` from a conditioned robust network (the robust design's ablation): the condition
    projection is dropped, every other weight is the checkpoint's."""
    torch.manual_seed(0)
    full = AberrationConditionedNet(NetConfig(**{**TINY.to_dict(), "start_input": True}), NORM)
    ablated = AberrationConditionedNet(NetConfig(**{**TINY.to_dict(), "start_input": True, "condition": False}),
                                       NORM)
    state = widened_state(full.state_dict(), ablated)
    assert not any(k.startswith("condition_projection.") for k in state)
    ablated.load_state_dict(state)
    for name, value in ablated.state_dict().items():
        torch.testing.assert_close(value, full.state_dict()[name], rtol=0, atol=0)


def test_init_config_check_allows_dropping_the_token_of_a_robust_network_only(tmp_path):
    from estimator.net.train import TrainConfig, initial_state

    robust = NetConfig(**{**TINY.to_dict(), "start_input": True})
    path = _checkpoint(tmp_path, robust)
    ablation = NetConfig(**{**robust.to_dict(), "condition": False})
    _, config = initial_state(TrainConfig(data_dir=tmp_path, out_dir=tmp_path / "run", net=ablation,
                                        init_checkpoint=path))
    assert config.init_sha256 is not None
    paper = tmp_path / "paper"
    paper.mkdir()
    paper_path = _checkpoint(paper, NetConfig(conv_channels=(4, 4, 8, 8, 8, 8), head_widths=(16, 8)))
    with pytest.raises(ValueError, match="no-condition"):
        initial_state(TrainConfig(data_dir=tmp_path, out_dir=tmp_path / "run",
                                net=NetConfig(conv_channels=(4, 4, 8, 8, 8, 8), head_widths=(16, 8),
                                              condition=False), init_checkpoint=paper_path))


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


def test_robust_notoken_takes_only_the_prior_s_tilt(tmp_path):
    """net-notoken of the robust design: the other four terms of the prior change nothing; the tilt moves
    the position by its exact shift, as in ``net``. The evaluation pairs it with ``net``."""
    import estimator
    from estimator.evaluate.runner import ABLATION, ABLATION_ROBUST, ablation_pair
    from estimator.net.inputs import tilt_shift_px

    path = _checkpoint(tmp_path, NetConfig(**{**TINY.to_dict(), "start_input": True, "condition": False}))
    est = estimator.get("net-notoken", checkpoint=path)
    windows, priors = _windows(6, seed=7)
    phi = np.linspace(-2.0, 2.0, 6)
    base = est.estimate(windows, priors, azimuth_rad=phi)
    other = priors.copy()
    other[:, :4] = np.random.default_rng(8).uniform(-3, 3, (6, 4))
    np.testing.assert_array_equal(est.estimate(windows, other, azimuth_rad=phi).xy, base.xy)
    tilted = priors.copy()
    tilted[:, 4] += 0.7
    shift = tilt_shift_px(tilted, phi, 1.5) - tilt_shift_px(priors, phi, 1.5)
    np.testing.assert_allclose(est.estimate(windows, tilted, azimuth_rad=phi).xy, base.xy - shift, atol=1e-9)
    assert ablation_pair({"net-notoken": est}) == ABLATION_ROBUST
    paper = tmp_path / "paper"
    paper.mkdir()
    paper_est = estimator.get("net-notoken", checkpoint=_checkpoint(paper, NetConfig(
        conv_channels=(4, 4, 8, 8, 8, 8), head_widths=(16, 8), condition=False)))
    assert ablation_pair({"net-notoken": paper_est}) == ABLATION == ablation_pair({})
    # the paper design's ablation ignores the prior, so it takes any azimuth
    np.testing.assert_array_equal(paper_est.estimate(windows, priors, azimuth_rad=phi).xy,
                                  paper_est.estimate(windows, None).xy)


def test_robust_notoken_exports_to_onnx_with_parity(tmp_path):
    from estimator.net.onnx_export import OnnxPredictor, export_checkpoint, robust_parity

    path = _checkpoint(tmp_path, NetConfig(**{**TINY.to_dict(), "start_input": True, "condition": False}))
    predictor = NetPredictor(path)
    runner = OnnxPredictor(export_checkpoint(path, tmp_path / "net-notoken.onnx"))
    assert runner.condition is False and runner.start_input
    windows, priors = _windows(16, seed=9)
    check = robust_parity(predictor.model, runner, windows, priors, 1.1)
    assert check["ok"], check
