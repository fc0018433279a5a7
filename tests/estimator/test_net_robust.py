"""The robust network design: its inputs, loss, training range, uncertainty, flags and the azimuth path."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from stat_checks import check_sd

import estimator
from estimator.base import Flag
from estimator.net.checkpoint import save_checkpoint
from estimator.net.inputs import prepare, tilt_shift_px
from estimator.net.model import N_CONDITION_ROBUST, AberrationConditionedNet, NetConfig, Normalisation
from estimator.net.predict import NetPredictor, out_of_range
from estimator.net.train import TrainConfig, edge_weights, gaussian_nll, perturb_condition, train
from simulator.dataset.config import DatasetConfig
from simulator.dataset.generate import make_samples, spot_model
from simulator.optics import SpotModel

torch.set_num_threads(1)

TINY = NetConfig(conv_channels=(4, 4, 8, 8, 8, 8), head_widths=(16, 8), design="robust", conv_dropout=0.0,
                 head_dropout=0.0)
P = 1.5


@pytest.fixture(scope="module")
def model() -> SpotModel:
    return SpotModel(P, 0.4, window=32)


def test_tilt_moves_the_spot_by_p_over_pi_along_the_azimuth(model):
    """The tilt term is a linear pupil phase: removing it moves the noiseless spot by exactly the shift."""
    from simulator.dataset.generate import cog

    seidel = np.array([[1.0, 2.0, -1.5, 0.5, 2.5], [0.0, 0.0, 0.0, 0.0, -1.0]])
    centres = np.array([[15.5, 15.0], [16.0, 15.5]])
    for phi in (0.0, math.pi / 4, math.pi / 2, 2.0):
        az = np.full(2, phi)
        with_tilt = cog(model(seidel, centres, azimuth_rad=az))
        without = cog(model(seidel * [1, 1, 1, 1, 0], centres, azimuth_rad=az))
        np.testing.assert_allclose(with_tilt - without, tilt_shift_px(seidel, az, P), atol=1e-6)


def test_prepared_inputs_are_the_window_frame_aberration_and_levels(model):
    rng = np.random.default_rng(3)
    seidel = rng.uniform(-3, 3, (4, 5))
    phi = rng.uniform(0, 2 * np.pi, 4)
    expected = 5e4 * model(seidel, np.full((4, 2), 15.5), azimuth_rad=phi) + 20.0
    windows = rng.poisson(expected).astype(np.float64)
    inputs = prepare(windows, seidel, phi, P)
    c = inputs.condition.astype(np.float64)
    assert inputs.condition.shape == (4, N_CONDITION_ROBUST) and inputs.windows.dtype == np.float32
    np.testing.assert_allclose(c[:, 0], seidel[:, 0], rtol=1e-6)
    np.testing.assert_allclose(c[:, 1] + 1j * c[:, 2], seidel[:, 1] * np.exp(1j * phi), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(c[:, 3] + 1j * c[:, 4], seidel[:, 2] * np.exp(2j * phi), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(c[:, 5], seidel[:, 3], rtol=1e-6)
    amplitude = windows.max(axis=(1, 2)) - np.median(windows[:, [0, 1, -2, -1]].reshape(4, -1), axis=1)
    assert np.all(np.abs(c[:, 6] - np.log10(amplitude)) < 0.05)   # border median of the frame vs of 4 rows
    # the prepared window peaks at 1 where the peak pixel is
    np.testing.assert_allclose(inputs.windows.max(axis=(1, 2)), 1.0, rtol=1e-6)
    assert np.all(c[:, 7] < 0)                                       # border noise below the peak


def test_gaussian_nll_is_minimised_by_the_true_mean_and_sigma():
    torch.manual_seed(0)
    target = torch.randn(20000, 2, dtype=torch.float64) * 0.3 + 1.0
    scale = torch.tensor(1.0, dtype=torch.float64)

    def loss(mu, sigma):
        pred = torch.cat([torch.full((20000, 2), mu), torch.full((20000, 2), math.log(sigma))], dim=1)
        return float(gaussian_nll(pred.to(torch.float64), target, scale))

    best = loss(1.0, 0.3)
    assert best < loss(1.05, 0.3) and best < loss(1.0, 0.25) and best < loss(1.0, 0.36)
    # the closed form at the optimum: log sigma + 1/2 per axis
    assert abs(best - 2 * (math.log(0.3) + 0.5)) < 0.02


def test_edge_weights_take_the_start_features_and_keep_a_mean_of_one():
    c = torch.zeros(8, N_CONDITION_ROBUST + 2)
    c[0, N_CONDITION_ROBUST] = 7.0 / 4.0            # start 7 px right of the centre (features are offset / 4 px)
    c[1, N_CONDITION_ROBUST + 1] = -6.5 / 4.0       # 6.5 px below
    c[2, N_CONDITION_ROBUST] = 5.9 / 4.0            # inside 6 px
    w = edge_weights(c, 3.0, 6.0)
    assert w.dtype == torch.float32 and abs(float(w.mean()) - 1.0) < 1e-6
    np.testing.assert_allclose(w.numpy(), np.array([3, 3, 1, 1, 1, 1, 1, 1]) / 1.5, rtol=1e-6)
    with pytest.raises(ValueError, match="start features"):
        edge_weights(torch.zeros(4, N_CONDITION_ROBUST), 3.0, 6.0)


def test_weighted_nll_is_the_weighted_mean_of_the_per_spot_terms():
    torch.manual_seed(1)
    pred, target = torch.randn(6, 4, dtype=torch.float64), torch.randn(6, 2, dtype=torch.float64)
    scale = torch.tensor(0.5, dtype=torch.float64)
    weight = torch.tensor([2.0, 0.5, 1.0, 1.0, 1.5, 0.0], dtype=torch.float64)
    one_by_one = [float(gaussian_nll(pred[i:i + 1], target[i:i + 1], scale)) for i in range(6)]
    assert abs(float(gaussian_nll(pred, target, scale, weight=weight)) - float(np.dot(weight.numpy(), one_by_one)) / 6) < 1e-12
    assert abs(float(gaussian_nll(pred, target, scale, weight=torch.ones(6, dtype=torch.float64)))
               - float(gaussian_nll(pred, target, scale))) < 1e-12


def test_edge_weight_is_refused_without_the_start_input(tmp_path):
    with pytest.raises(ValueError, match="edge_weight"):
        TrainConfig(data_dir="d", out_dir=str(tmp_path), net=TINY, edge_weight=3.0)
    with pytest.raises(ValueError, match="edge_px"):
        TrainConfig(data_dir="d", out_dir=str(tmp_path), net=dataclasses.replace(TINY, start_input=True),
                    edge_weight=3.0, edge_px=16.0)
    TrainConfig(data_dir="d", out_dir=str(tmp_path), net=dataclasses.replace(TINY, start_input=True), edge_weight=3.0)


def test_condition_noise_spares_the_level_features():
    gen = torch.Generator().manual_seed(1)
    c = torch.ones(1000, N_CONDITION_ROBUST)
    out = perturb_condition(c, 0.1, gen, columns=6)
    assert torch.all(out[:, 6:] == 1.0)
    # 1 (1 + 0.1 eps): the first six columns are normal with mean 1 and sd 0.1 (6000 draws; 1e-4)
    check_sd(out[:, :6].numpy().reshape(-1), 0.1, mean=1.0, p_false=1e-4)


def test_out_of_range_flags_components_beyond_the_training_range():
    rng = {"condition_min": [-1.0] * 8, "condition_max": [1.0] * 8}
    c = np.zeros((3, 8))
    c[1, 2] = 1.01        # inside the 2 % margin
    c[2, 7] = -1.2
    np.testing.assert_array_equal(out_of_range(c, rng), [False, False, True])
    assert not out_of_range(c, None).any()


@pytest.fixture(scope="module")
def robust_run(tmp_path_factory):
    """A tiny robust network trained for two epochs on a tiny extended data set (random azimuths, noise
    ranges), through the same generator and trainer as the shipped one."""
    from simulator.dataset.generate import generate

    root = tmp_path_factory.mktemp("robust")
    config = DatasetConfig(n=120, seed=4, snr_db_range=(20.0, 40.0), background_e_range=(0.0, 30.0),
                           read_noise_e_range=(0.0, 8.0), random_azimuth=True, seidel_range_rad=math.pi,
                           shard_size=60)
    generate(config, root / "data", progress=False)
    cfg = TrainConfig(data_dir=str(root / "data"), out_dir=str(root / "run"), net=TINY, epochs=2, batch_size=16,
                      lr=3e-3, warmup_epochs=0.5, threads=1, progress=False, condition_noise=0.01)
    train(cfg)
    return root, config


def test_edge_weighted_training_logs_the_weighted_fraction(robust_run, tmp_path):
    import json

    root, _ = robust_run
    cfg = TrainConfig(data_dir=str(root / "data"), out_dir=str(tmp_path / "run"),
                      net=dataclasses.replace(TINY, start_input=True), epochs=1, batch_size=16, lr=1e-3,
                      warmup_epochs=0.0, threads=1, progress=False, condition_noise=0.0, edge_weight=3.0, edge_px=2.0)
    result = train(cfg)
    start = json.loads((tmp_path / "run" / "train_log.jsonl").read_text().splitlines()[0])
    assert 0.0 < start["edge_fraction"] < 1.0 and start["config"]["edge_weight"] == 3.0
    assert math.isfinite(result.best_val_rmse_px)


def test_training_records_the_range_and_optics(robust_run):
    from estimator.net.checkpoint import load_checkpoint

    root, _ = robust_run
    state = load_checkpoint(root / "run" / "best.pt")
    assert state["net_config"]["design"] == "robust"
    assert state["optics"] == {"pixels_per_lambda_f_over_d": 1.5}
    lo, hi = np.array(state["input_range"]["condition_min"]), np.array(state["input_range"]["condition_max"])
    assert lo.shape == (8,) and np.all(lo < hi) and np.all(np.abs(hi[:6]) <= math.pi + 1e-6)


def test_net_estimates_at_any_azimuth_with_sigma_and_flags(robust_run):
    root, config = robust_run
    est = estimator.get("net", checkpoint=root / "run" / "best.pt")
    samples = make_samples(config, np.arange(1000, 1008), spot_model(config))
    res = est.estimate(samples["windows"], samples["seidel"], azimuth_rad=samples["azimuth_rad"])
    assert res.sigma_xy is not None and res.sigma_xy.shape == (8, 2) and np.all(res.sigma_xy > 0)
    assert np.all(np.isfinite(res.xy))
    # the azimuth enters: the same window at another azimuth gives another answer
    other = est.estimate(samples["windows"], samples["seidel"], azimuth_rad=samples["azimuth_rad"] + 1.0)
    assert np.abs(other.xy - res.xy).max() > 1e-4
    # a rigid move of the window moves the answer through the origins, exactly
    moved = est.estimate(samples["windows"], samples["seidel"], origins=np.full((8, 2), 100.0),
                         azimuth_rad=samples["azimuth_rad"])
    np.testing.assert_allclose(moved.xy, res.xy + 100.0, atol=1e-10)
    # a prior far outside the training range is flagged, not refused
    far = est.estimate(samples["windows"], samples["seidel"] * 4, azimuth_rad=samples["azimuth_rad"])
    assert np.all(far.flags & Flag.OUT_OF_RANGE)


def test_net_returns_the_centre_for_windows_without_signal(robust_run):
    root, _ = robust_run
    est = estimator.get("net", checkpoint=root / "run" / "best.pt")
    for windows in (np.zeros((2, 32, 32)), -np.ones((2, 32, 32)), np.full((2, 32, 32), 7.0)):
        res = est.estimate(windows, np.zeros((2, 5)))
        assert np.all(res.flags & Flag.NO_SIGNAL)
        np.testing.assert_array_equal(res.xy, np.full((2, 2), 15.5))
        assert np.all(np.isinf(res.sigma_xy))


def test_net_locates_a_spot_whose_start_finds_no_pixel_above_threshold(robust_run):
    """A window with no pixel above the start's 3-sigma threshold is flagged NO_SIGNAL but keeps the
    network's own position (start = window centre, as in training) and a finite sigma."""
    root, _ = robust_run
    est = estimator.get("net", checkpoint=root / "run" / "best.pt", sigma_calibration="off")
    rng = np.random.default_rng(5)
    windows = 20.0 + rng.uniform(-1.0, 1.0, (3, 32, 32))  # border MAD sigma ~0.74: threshold ~22.2 > max
    windows[:, 14:18, 12:16] += 0.8  # a faint blob off centre, still below the threshold
    seidel = np.zeros((3, 5))
    inputs = prepare(windows, seidel, np.zeros(3), P, start_input=False)
    assert np.all(inputs.flags & Flag.NO_SIGNAL)
    np.testing.assert_array_equal(inputs.start_xy, np.full((3, 2), 15.5))
    res = est.estimate(windows, seidel)
    assert np.all(res.flags & Flag.NO_SIGNAL)
    assert np.all(np.isfinite(res.sigma_xy)) and np.all(res.sigma_xy > 0)
    raw = NetPredictor(root / "run" / "best.pt").forward_prepared(inputs.windows, inputs.condition)
    np.testing.assert_allclose(res.xy, 15.5 + raw[:, :2], atol=1e-9)
    np.testing.assert_allclose(res.sigma_xy, np.exp(raw[:, 2:]), rtol=1e-9)


@pytest.mark.parametrize("argument", ["windows", "priors"])
def test_non_finite_inputs_raise_naming_the_argument_at_the_predictor(robust_run, argument):
    root, _ = robust_run
    predictor = NetPredictor(root / "run" / "best.pt")
    windows, priors = np.ones((2, 32, 32)), np.zeros((2, 5))
    (windows if argument == "windows" else priors)[1, 0, ...] = np.nan
    with pytest.raises(ValueError, match=argument):
        predictor.predict(windows, priors)


def test_paper_predictor_refuses_nan_too(tmp_path):
    net = AberrationConditionedNet(NetConfig(conv_channels=(4, 4, 8, 8, 8, 8), head_widths=(16, 8)),
                                   Normalisation())
    save_checkpoint({"format": 1, "model": net.state_dict(), "net_config": net.config.to_dict(),
                     "normalisation": Normalisation().to_dict(), "manifest_hash": "0" * 64, "epoch": 0},
                    tmp_path / "p.pt")
    predictor = NetPredictor(tmp_path / "p.pt")
    windows = np.ones((2, 32, 32))
    windows[0, 3, 4] = np.inf
    with pytest.raises(ValueError, match=r"windows: entry \[0, 3, 4\]"):
        predictor.predict_bias(windows, np.zeros((2, 5)))


def test_estimators_refuse_a_checkpoint_of_the_other_design(robust_run, tmp_path):
    root, _ = robust_run
    with pytest.raises(ValueError, match="net"):
        estimator.get("net-paper", checkpoint=root / "run" / "best.pt")


def test_onnx_export_of_a_robust_network_gives_the_same_positions_sigma_and_flags(robust_run, tmp_path):
    from estimator.net.checkpoint import load_checkpoint, model_from_checkpoint
    from estimator.net.onnx_export import OnnxPredictor, export_checkpoint, robust_parity

    root, config = robust_run
    path = export_checkpoint(root / "run" / "best.pt", tmp_path / "net.onnx")
    onnx_net = OnnxPredictor(path)
    assert onnx_net.design == "robust" and onnx_net.input_range is not None
    samples = make_samples(config, np.arange(2000, 2016), spot_model(config))
    torch_net = NetPredictor(root / "run" / "best.pt")
    args = (samples["windows"], samples["seidel"] * 2.0, samples["azimuth_rad"])   # some out of range
    (xy_t, s_t, f_t), (xy_o, s_o, f_o) = torch_net.predict(*args), onnx_net.predict(*args)
    np.testing.assert_array_equal(f_t, f_o)
    np.testing.assert_allclose(xy_o, xy_t, atol=1e-5)
    np.testing.assert_allclose(s_o, s_t, rtol=1e-4)
    report = robust_parity(model_from_checkpoint(load_checkpoint(root / "run" / "best.pt")), onnx_net,
                           samples["windows"], samples["seidel"], samples["azimuth_rad"])
    assert report["ok"] and report["n"] == 16
    with pytest.raises(ValueError, match="priors"):
        onnx_net.predict(samples["windows"], np.full((16, 5), np.nan))


def test_curves_of_a_run_from_a_checkpoint_start_at_its_validation(tmp_path, monkeypatch):
    """A run started from a checkpoint draws that checkpoint's validation RMSE and NLL at epoch 0, joined to
    the validation curves, so a one-epoch stage shows what it changed; a run from scratch starts at epoch 1."""
    import estimator.net.train as train_module

    figures = []
    monkeypatch.setattr(train_module, "save_figure", lambda fig, path, **kw: figures.append(fig))
    history = [{"epoch": 0, "train_loss": -5.3, "train_rmse_px": 0.26, "val_rmse_px": 0.25, "val_nll": -5.54}]
    train_module._write_curves(history, tmp_path / "c.png", dropout=False, robust=True, start=(0.255, -5.539))
    train_module._write_curves(history, tmp_path / "d.png", dropout=False, robust=True)
    with_start, scratch = figures
    loss, rmse = with_start.axes
    val_nll = next(line for line in loss.lines if line.get_label() == "validation (Gaussian NLL)")
    val_rmse = next(line for line in rmse.lines if line.get_label() == "validation")
    np.testing.assert_array_equal(val_nll.get_xdata(), [0, 1])
    np.testing.assert_array_equal(val_nll.get_ydata(), [-5.539, -5.54])
    np.testing.assert_array_equal(val_rmse.get_ydata(), [0.255, 0.25])
    assert "validation, starting checkpoint" in [line.get_label() for line in rmse.lines]
    loss, rmse = scratch.axes
    assert all(list(line.get_xdata()) == [1] for line in loss.lines + rmse.lines)
    assert "validation, starting checkpoint" not in [line.get_label() for ax in scratch.axes for line in ax.lines]


def test_curves_label_a_weighted_training_loss(tmp_path, monkeypatch):
    import estimator.net.train as train_module

    figures = []
    monkeypatch.setattr(train_module, "save_figure", lambda fig, path, **kw: figures.append(fig))
    history = [{"epoch": 0, "train_loss": -5.3, "train_rmse_px": 0.26, "val_rmse_px": 0.25, "val_nll": -5.54}]
    for beta, weight in ((0.0, 1.0), (0.0, 3.0), (0.5, 3.0)):
        train_module._write_curves(history, tmp_path / "c.png", robust=True, nll_beta=beta, edge_weight=weight)
    labels = [fig.axes[0].lines[0].get_label() for fig in figures]
    assert labels == ["train", "train (edge weight 3)", "train (beta-NLL, beta 0.5, edge weight 3)"]
