"""Calibration priors: the geometry's local Seidel vectors at field points, and the calibration error."""
from __future__ import annotations

import tomllib

import numpy as np
import pytest
from detection_frames import SCENES
from stat_checks import check_mean, check_sd, z_bound

from simulator.detection import CALIBRATED_RELATIVE_ERROR, calibration_priors
from simulator.geometry import trace
from simulator.scene import load_scene, scene_from_dict


@pytest.mark.parametrize("name", ["wedge-49px", "wedge-115px"])
def test_exact_priors_equal_the_traced_local_seidel_vectors(name):
    scene = load_scene(SCENES / f"{name}.toml", {"ghosts.max_order": 3})
    traced = trace(scene, beam_tilt=(4e-6, 1e-6))
    xy = np.array([[s.x_px, s.y_px] for s in traced.spots])
    priors = calibration_priors(scene, xy)
    np.testing.assert_allclose(priors.seidel, [s.seidel_rad for s in traced.spots], rtol=0, atol=1e-12)
    np.testing.assert_allclose(priors.azimuth_rad, [s.seidel_azimuth_rad for s in traced.spots], rtol=0, atol=1e-12)
    np.testing.assert_allclose(priors.field_height, [s.field_height for s in traced.spots], rtol=1e-12)


def test_static_priors_follow_the_paths_in_the_detector_frame():
    front, rear = [0.5, 0.2, -0.1, 0.3, 0.05], [0.4, -0.3, 0.2, 0.1, 0.0]
    scene = load_scene(SCENES / "wedge-49px.toml", {"aberrations.type": "static", "aberrations.front_rad": front,
                                                     "aberrations.rear_rad": rear, "ghosts.max_order": 2})
    traced = trace(scene)
    xy = np.array([[s.x_px, s.y_px] for s in traced.spots])
    paths = [s.path for s in traced.spots]
    seidel, azimuth, _ = calibration_priors(scene, xy, paths=paths)
    np.testing.assert_array_equal(seidel, [s.seidel_rad for s in traced.spots])
    np.testing.assert_array_equal(seidel[paths.index("ghost2")], rear)
    np.testing.assert_array_equal(azimuth, np.zeros(len(paths)))
    with pytest.raises(ValueError, match="paths"):
        calibration_priors(scene, xy)


def test_no_aberrations_give_zero_priors():
    with open(SCENES / "wedge-49px.toml", "rb") as handle:
        data = tomllib.load(handle)
    del data["aberrations"]
    seidel, azimuth, _ = calibration_priors(scene_from_dict(data), [[100.0, 200.0], [900.5, 1500.25]])
    np.testing.assert_array_equal(seidel, np.zeros((2, 5)))
    np.testing.assert_array_equal(azimuth, np.zeros(2))


def test_perturbed_priors_have_the_stated_relative_spread():
    scene = load_scene(SCENES / "wedge-49px.toml")
    xy = np.random.default_rng(31).uniform(100.0, 1900.0, (20000, 2))
    exact = calibration_priors(scene, xy).seidel
    priors = calibration_priors(scene, xy, np.random.default_rng(32), CALIBRATED_RELATIVE_ERROR)
    assert CALIBRATED_RELATIVE_ERROR == 0.01
    z = (priors.seidel / exact - 1.0) / CALIBRATED_RELATIVE_ERROR
    # 20000 draws per coefficient, z ~ N(0, 1) independently: the mean, the sd and (Fisher's transform
    # atanh(r) sqrt(n - 3) ~ N(0, 1)) the 10 correlations, each family at a false-failure probability of 1e-4.
    check_mean(z, 0.0, sd=1.0, p_false=1e-4)
    check_sd(z, 1.0, mean=0.0, p_false=1e-4)
    corr = np.corrcoef(z.T)[np.triu_indices(5, 1)]
    assert np.all(np.abs(np.arctanh(corr)) * np.sqrt(len(z) - 3) <= z_bound(1e-4, k=corr.size)), corr
    again = calibration_priors(scene, xy, np.random.default_rng(32), CALIBRATED_RELATIVE_ERROR)
    np.testing.assert_array_equal(priors.seidel, again.seidel)
    np.testing.assert_array_equal(priors.azimuth_rad, calibration_priors(scene, xy).azimuth_rad)


def test_bad_prior_arguments_raise_value_error():
    scene = load_scene(SCENES / "wedge-49px.toml")
    with pytest.raises(ValueError, match="rng"):
        calibration_priors(scene, [[10.0, 10.0]], None, 0.01)
    with pytest.raises(ValueError, match="relative_error"):
        calibration_priors(scene, [[10.0, 10.0]], np.random.default_rng(0), -0.1)
    with pytest.raises(ValueError, match="positions"):
        calibration_priors(scene, [[np.nan, 10.0]])
