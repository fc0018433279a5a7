"""The ``azimuth_rad`` keyword of the estimator interface: what it changes (the MLE's model frame), what it
must not change (every existing call, the estimators that take no priors), its validation, and the exact
window-frame conversion :func:`estimator.base.window_frame_seidel`."""
from __future__ import annotations

import math

import numpy as np
import pytest

import estimator
from estimator.base import validate_azimuth, window_frame_seidel
from estimator.mle import MaximumLikelihood

# A bench-like field point (coma ~1 rad, as the wedge scenes' spots) at the old bench azimuth (-153 deg).
SEIDEL = np.array([[1.0, 1.6, 0.6, 0.26, 0.4]])
PHI = -2.6779
TRUTH = np.array([[15.23, 15.71]])
FLUX, BACKGROUND = 2e4, 2.0
PRIORLESS = ("cog", "tcog", "atcog", "iwcog", "gfit", "windowed")


@pytest.fixture(scope="module")
def mle():
    return MaximumLikelihood()


@pytest.fixture(scope="module")
def rotated_window(mle):
    """Noiseless window of a spot whose aberration frame is rotated by ``PHI``."""
    return FLUX * mle.model(SEIDEL, TRUTH, np.array([PHI])) + BACKGROUND


def test_mle_with_matching_azimuth_recovers_the_truth(mle, rotated_window):
    """Prior and azimuth of the spot: the fit returns the paraxial point to < 1e-4 px (float32 model)."""
    result = mle.estimate(rotated_window, SEIDEL, azimuth_rad=np.array([PHI]))
    np.testing.assert_allclose(result.xy, TRUTH, rtol=0, atol=1e-4)
    assert not result.flags.any()
    assert np.array_equal(mle(rotated_window, SEIDEL, azimuth_rad=np.array([PHI])), result.xy)


def test_mle_without_azimuth_is_biased_which_is_why_the_keyword_exists(mle, rotated_window):
    """Omitting the azimuth renders coma and tilt along +x instead of along the field radius: the fit
    lands more than 0.05 px away (measured 0.63 px here), three orders above the matched fit's error."""
    xy = mle(rotated_window, SEIDEL)
    assert np.hypot(*(xy - TRUTH)[0]) > 0.05


def test_mle_azimuth_zero_and_omitted_are_identical(mle):
    """Every existing call (no keyword) is the azimuth-0 call, bit for bit."""
    window = FLUX * mle.model(SEIDEL, TRUTH) + BACKGROUND
    a = mle.estimate(window, SEIDEL, np.array([[100.0, 200.0]]))
    b = mle.estimate(window, SEIDEL, np.array([[100.0, 200.0]]), azimuth_rad=0.0)
    np.testing.assert_array_equal(a.xy, b.xy)
    np.testing.assert_array_equal(a.sigma_xy, b.sigma_xy)
    np.testing.assert_allclose(a.xy, TRUTH + [100.0, 200.0], rtol=0, atol=1e-4)


def test_mle_sigma_is_the_bound_of_the_rotated_model(mle, rotated_window):
    """The fit's uncertainty is the CRLB of the rotated spot at the truth (the bound gets the azimuth)."""
    result = mle.estimate(rotated_window, SEIDEL, azimuth_rad=np.array([PHI]))
    bound = estimator.crlb(SEIDEL, TRUTH, FLUX, BACKGROUND, 3.0, model=mle.model, azimuth_rad=np.array([PHI]))
    np.testing.assert_allclose(result.sigma_xy[0], [bound.sigma_x[0], bound.sigma_y[0]], rtol=1e-4)


@pytest.mark.parametrize("name", PRIORLESS)
def test_estimators_without_priors_ignore_the_azimuth(name, rotated_window):
    """The CoG family, the windowed centroid and the Gaussian fit give the same positions bit for bit."""
    est = estimator.get(name)
    np.testing.assert_array_equal(est(rotated_window, SEIDEL, azimuth_rad=np.array([PHI])),
                                  est(rotated_window, SEIDEL))


@pytest.mark.parametrize("bad, message", [
    (np.array([0.0, 1.0]), r"azimuth_rad: shape \(2,\) must be \(\) or \(1,\)"),
    (np.array([np.nan]), r"azimuth_rad: entry 0 is nan"),
    (np.inf, r"azimuth_rad: entry 0 is inf"),
    ("north", r"azimuth_rad: 'north' is not a real number"),
])
def test_bad_azimuth_is_rejected_naming_it(mle, rotated_window, bad, message):
    for est in (mle, estimator.get("cog")):
        with pytest.raises(ValueError, match=message):
            est.estimate(rotated_window, SEIDEL, azimuth_rad=bad)


def test_scalar_azimuth_applies_to_every_spot():
    np.testing.assert_array_equal(validate_azimuth(0.5, 3), [0.5, 0.5, 0.5])
    np.testing.assert_array_equal(validate_azimuth(None, 2), [0.0, 0.0])


def test_window_frame_seidel_is_exact_at_zero_and_pi(mle):
    """At azimuth 0 and pi (mod 2 pi) the five window-frame numbers render the same window as the rotated
    prior, to float32 rounding of the model (1e-9 of the peak-normalised intensity)."""
    rng = np.random.default_rng(5)
    seidel = rng.uniform(-2.0, 2.0, (6, 5))
    phi = np.array([0.0, math.pi, -math.pi, 2 * math.pi, 3 * math.pi, -4 * math.pi])
    centres = np.full((6, 2), 15.5)
    window = window_frame_seidel(seidel, phi)
    np.testing.assert_array_equal(window[[0, 3, 5]], seidel[[0, 3, 5]])
    np.testing.assert_array_equal(window[1], seidel[1] * [1, -1, 1, 1, -1])
    rotated = mle.model(seidel, centres, phi)
    unrotated = mle.model(window, centres)
    assert np.abs(rotated - unrotated).max() < 1e-6 * rotated.max()


def test_window_frame_seidel_rejects_other_azimuths_naming_them():
    with pytest.raises(ValueError, match=r"azimuth_rad: entry 1 is 0\.1 rad"):
        window_frame_seidel(np.ones((2, 5)), [0.0, 0.1])
    with pytest.raises(ValueError, match="azimuth_rad"):
        window_frame_seidel(np.ones((1, 5)), [math.pi + 1e-6])
    out = window_frame_seidel(np.ones((1, 5)), [math.pi + 1e-6], atol=1e-5)
    np.testing.assert_array_equal(out, [[1, -1, 1, 1, -1]])
    with pytest.raises(ValueError, match="seidel"):
        window_frame_seidel(np.ones((1, 4)), [0.0])


def test_paper_network_takes_rotated_priors_in_the_window_frame(tmp_path):
    """At azimuth pi the window-frame prior is (S1, -S2, S3, S4, -S5): the paper's network must see exactly
    that, and refuses azimuths its five numbers cannot express."""
    import torch

    torch.set_num_threads(1)
    from estimator.net.checkpoint import save_checkpoint
    from estimator.net.model import AberrationConditionedNet, NetConfig, Normalisation

    model = AberrationConditionedNet(NetConfig(), Normalisation(image_mean=0.1, image_std=0.2,
                                                                 bias_scale_px=2.0))
    path = tmp_path / "net.pt"
    save_checkpoint({"format": 1, "model": model.state_dict(), "net_config": NetConfig().to_dict(),
                     "normalisation": {"image_mean": 0.1, "image_std": 0.2, "seidel_scale_rad": 4 * np.pi,
                                       "bias_scale_px": 2.0}, "manifest_hash": "0" * 64, "epoch": 0}, path)
    est = estimator.get("net-paper", checkpoint=path)
    rng = np.random.default_rng(5)
    windows = rng.uniform(0, 100, (3, 32, 32))
    seidel = rng.uniform(-4, 4, (3, 5))
    at_pi = est(windows, seidel, azimuth_rad=np.pi)
    np.testing.assert_array_equal(at_pi, est(windows, seidel * np.array([1, -1, 1, 1, -1])))
    with pytest.raises(ValueError, match="azimuth_rad"):
        est(windows, seidel, azimuth_rad=0.3)
