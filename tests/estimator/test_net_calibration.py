"""The sigma calibration of a robust network (``estimator.net.calibration``, ``net``'s ``sigma_calibration``)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import estimator
from estimator.net.calibration import (
    COVERAGE,
    SigmaCalibration,
    calibration_path,
    load_calibration,
    window_keys,
)
from estimator.net.estimator import DEFAULT_CHECKPOINTS
from simulator.errors import UsageError
from simulator.io.atomic import file_sha256


def _windows(noise: np.ndarray, peak: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Flat 32 x 32 windows of noise ``noise`` (e-) with one bright pixel ``peak`` above 10 e- in the middle."""
    w = 10.0 + noise[:, None, None] * rng.standard_normal((noise.size, 32, 32))
    w[:, 16, 16] = 10.0 + peak
    return w


def test_window_keys_measure_the_border_noise_and_the_peak():
    """Border noise: the mean over 50 windows within 5 % (one window's MAD of 240 border pixels scatters by
    ~8 %); the SNR proxy within 0.3 dB of its formula at the true values."""
    rng = np.random.default_rng(3)
    noise = np.repeat([1.0, 5.0, 20.0], 50)
    peak = np.repeat([1e3, 1e4, 1e5], 50)
    snr, measured = window_keys(_windows(noise, peak, rng))
    np.testing.assert_allclose(measured.reshape(3, 50).mean(axis=1), [1.0, 5.0, 20.0], rtol=0.05)
    expected = 20 * np.log10(peak / np.sqrt(peak + noise ** 2))
    np.testing.assert_allclose(snr.reshape(3, 50).mean(axis=1), expected.reshape(3, 50).mean(axis=1), atol=0.3)


def test_fit_recovers_the_scale_of_each_cell_and_apply_divides_it_out():
    """Errors drawn with sigma twice the stated one in the noisy cells and half in the quiet ones: the
    fitted factors are 2 and 0.5 (within the sampling error of a 68th percentile of 2,000 draws), and the
    calibrated sigma covers 68.3 % in each cell."""
    rng = np.random.default_rng(4)
    n = 4000
    noise = np.where(np.arange(n) < n // 2, 1.0, 20.0)
    windows = _windows(noise, np.full(n, 1e4), rng)
    true_scale = np.where(noise > 5, 2.0, 0.5)
    stated = np.full((n, 2), 0.1)
    errors = stated * true_scale[:, None] * rng.standard_normal((n, 2))
    cal = SigmaCalibration.fit(windows, errors, stated, snr_edges_db=(30.0,), noise_edges_e=(5.0,),
                               checkpoint_sha256="x" * 64)
    factors = np.asarray(cal.factors)
    assert factors[1, 0] == pytest.approx(0.5, rel=0.05) and factors[1, 1] == pytest.approx(2.0, rel=0.05)
    assert factors[0, 0] == factors[0, 1] == 1.0              # empty cells keep 1
    z = np.abs(errors / cal.apply(windows, stated))
    for sel in (noise < 5, noise > 5):
        assert np.mean(z[sel] <= 1) == pytest.approx(COVERAGE, abs=0.02)
    assert np.isinf(cal.apply(windows[:1], np.full((1, 2), np.inf))).all()


def test_a_table_must_be_well_formed():
    with pytest.raises(UsageError, match="factors"):
        SigmaCalibration((1.0,), (2.0,), ((1.0, 1.0),), "x")
    with pytest.raises(UsageError, match="snr_edges_db"):
        SigmaCalibration((2.0, 1.0), (2.0,), ((1.0, 1.0),) * 3, "x")
    with pytest.raises(UsageError, match="factors"):
        SigmaCalibration((1.0,), (2.0,), ((1.0, -1.0), (1.0, 1.0)), "x")


def test_the_shipped_calibration_belongs_to_the_shipped_checkpoint_and_is_applied():
    """``net`` loads ``net.sigma-calibration.json`` (fitted for that checkpoint's bytes) and its sigma is
    the network's own times the table's factor; ``sigma_calibration="off"`` gives the network's own."""
    ckpt = DEFAULT_CHECKPOINTS["net"]
    path = calibration_path(ckpt)
    assert path.is_file()
    raw = json.loads(path.read_text())
    assert raw["checkpoint_sha256"] == file_sha256(ckpt)
    assert all(d["split"] != "test" for d in raw["fitted_on"]["data"])     # fitted on held-out spots only
    calibrated, own = estimator.get("net"), estimator.get("net", sigma_calibration="off")
    assert calibrated.calibration is not None and own.calibration is None
    from simulator.optics import SpotModel

    rng = np.random.default_rng(5)
    seidel = rng.uniform(-1.0, 1.0, (6, 5))
    image = SpotModel(1.5, 0.4)(seidel, 15.5 + rng.uniform(-1, 1, (6, 2)))
    windows = rng.poisson(3e4 * image + 2.0) + rng.normal(0.0, 3.0, image.shape)
    a, b = calibrated.estimate(windows, seidel), own.estimate(windows, seidel)
    np.testing.assert_array_equal(a.xy, b.xy)
    np.testing.assert_allclose(a.sigma_xy, calibrated.calibration.apply(windows, b.sigma_xy), rtol=1e-12)


def test_a_calibration_of_another_checkpoint_is_refused(tmp_path):
    ckpt = DEFAULT_CHECKPOINTS["net"]
    table = SigmaCalibration((20.0,), (5.0,), ((1.0, 1.0), (1.0, 1.0)), "0" * 64)
    other = tmp_path / "other.sigma-calibration.json"
    other.write_text(table.to_json())
    with pytest.raises(UsageError, match="sigma_calibration.*rerun scripts/net_calibrate_sigma.py"):
        load_calibration(other, ckpt)
    with pytest.raises(UsageError, match="sigma_calibration"):
        estimator.get("net", sigma_calibration=str(other))
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(UsageError, match="sigma_calibration"):
        load_calibration(broken, ckpt)
    assert math.isfinite(COVERAGE) and abs(COVERAGE - 0.6827) < 1e-4
