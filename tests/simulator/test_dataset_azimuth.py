"""A data set at one fixed field azimuth (``DatasetConfig.azimuth_rad``, ``doublespot dataset --azimuth``)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from simulator.dataset.config import DatasetConfig
from simulator.dataset.generate import draw_parameters, make_samples, spot_model


def test_fixed_azimuth_draws_nothing_and_rotates_the_spot():
    paper = DatasetConfig(n=40, seed=3)
    turned = DatasetConfig(n=40, seed=3, azimuth_rad=math.pi / 4)
    idx = np.arange(6)
    _, a = draw_parameters(paper, idx)
    _, b = draw_parameters(turned, idx)
    for key in ("seidel", "truth_xy", "snr_db"):
        np.testing.assert_array_equal(a[key], b[key])       # the same spots: no extra draw
    np.testing.assert_array_equal(b["azimuth_rad"], np.full(6, math.pi / 4))
    assert "azimuth_rad" not in a
    model = spot_model(paper)
    samples = make_samples(turned, idx, model)
    np.testing.assert_array_equal(samples["azimuth_rad"], np.full(6, math.pi / 4))
    # The windows are those of the rotated model at the drawn parameters (noise aside): compare means.
    rotated = model(b["seidel"], b["truth_xy"], azimuth_rad=b["azimuth_rad"])
    upright = model(b["seidel"], b["truth_xy"])
    assert np.abs(rotated - upright).max() > 1e-3      # the azimuth changes the spots with coma/astigmatism
    assert np.corrcoef(samples["windows"].ravel(), rotated.ravel())[0, 1] > \
        np.corrcoef(samples["windows"].ravel(), upright.ravel())[0, 1]


def test_fixed_azimuth_in_the_manifest_only_when_given():
    assert "azimuth_rad" not in DatasetConfig().to_dict()
    d = DatasetConfig(azimuth_rad=2.0).to_dict()
    assert d["azimuth_rad"] == 2.0
    assert DatasetConfig.from_dict(d) == DatasetConfig(azimuth_rad=2.0)


@pytest.mark.parametrize("kwargs, match", [
    ({"azimuth_rad": float("nan")}, "azimuth_rad = nan: must be a finite real number"),
    ({"azimuth_rad": True}, "azimuth_rad = True: must be a finite real number"),
    ({"azimuth_rad": 1.0, "random_azimuth": True}, "exclude each other"),
])
def test_bad_fixed_azimuth_is_refused_naming_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DatasetConfig(**kwargs)
