"""The forward-model value object :class:`simulator.optics.ForwardModel`: the data set's defaults in one
place, the dictionary of the manifest's ``config``, its spot model, and the window-frame Seidel algebra
beside the Seidel coefficients."""
from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest

from simulator.dataset import DatasetConfig
from simulator.optics import ForwardModel, Numerics, SpotModel
from simulator.optics.forward import NOISE_KEYS, OPTICS_KEYS

ROOT = Path(__file__).resolve().parents[2]

#: ``DatasetConfig().to_dict()`` as every data set manifest of the paper's set stores it: a change here
#: changes the bytes of every manifest.
PAPER_CONFIG = {
    "n": 50_000, "seed": 0, "split_fractions": [0.7, 0.15, 0.15], "seidel_range_rad": 4 * np.pi,
    "snr_db_range": [5.0, 30.0], "translation_px": 5.0, "window": 32, "pixels_per_lambda_f_over_d": 1.5,
    "w0_over_r": 0.4, "stop": False, "background_e": 2.0, "read_noise_e": 3.0, "shard_size": 5000,
    "numerics": {"pupil_samples": 96, "subpixel": 2, "subpixel_rule": "gauss-legendre", "dtype": "float32",
                 "tail_amplitude": 1e-6, "alias_tolerance": 1e-6, "batch_size": 1024},
}


def test_the_data_set_config_is_unchanged_and_takes_its_defaults_from_the_forward_model():
    config = DatasetConfig()
    assert json.dumps(config.to_dict()) == json.dumps(PAPER_CONFIG)
    assert config.forward_model == ForwardModel()
    fm = ForwardModel()
    assert {k: getattr(config, k) for k in (*OPTICS_KEYS, "numerics", "background_e", "read_noise_e")} == \
        {k: getattr(fm, k) for k in (*OPTICS_KEYS, "numerics", "background_e", "read_noise_e")}


def test_every_estimator_default_is_the_forward_models():
    from estimator.bound import DEFAULT_OPTICS
    from estimator.corrected import CorrectedATCoG
    from estimator.mle import MaximumLikelihood
    from estimator.spacing.roster import Optics

    fm = ForwardModel()
    fields = {f.name: f.default for f in dataclasses.fields(MaximumLikelihood)}
    assert {k: fields[k] for k in (*OPTICS_KEYS, "read_noise_e")} == {**fm.optics(), "read_noise_e": fm.read_noise_e}
    fields = {f.name: f.default for f in dataclasses.fields(CorrectedATCoG)}
    assert {k: fields[k] for k in OPTICS_KEYS} == fm.optics()
    assert Optics() == fm and DEFAULT_OPTICS == fm.optics()


@pytest.mark.parametrize("path", ["estimator/mle.py", "estimator/corrected.py", "estimator/bound.py",
                                  "estimator/spacing/roster.py", "estimator/evaluate/runner.py",
                                  "simulator/dataset/config.py", "simulator/dataset/generate.py"])
def test_the_optics_defaults_are_declared_in_one_place(path):
    """No module but ``simulator/optics/forward.py`` spells the data set's sampling as a number."""
    text = (ROOT / path).read_text()
    pattern = r"(pixels_per_lambda_f_over_d|w0_over_r|read_noise_e|background_e)\"?\s*[:=][^=\n,)]*?\b(1\.5|0\.4|3\.0|2\.0)\b"
    assert not re.findall(pattern, text), f"{path} declares a data set default itself"


@pytest.mark.parametrize("fm", [
    ForwardModel(),
    ForwardModel(pixels_per_lambda_f_over_d=2.0, w0_over_r=0.5, window=24, stop=True,
                 numerics=Numerics(pupil_samples=128, dtype="float64"), background_e=5.0, read_noise_e=1.5,
                 adc=(2.0, 12, 100.0), background_e_range=(0.0, 10.0), read_noise_e_range=(1.0, 4.0)),
], ids=["default", "every-field"])
def test_dict_round_trip_matches_the_manifest_config(fm):
    d = fm.to_dict()
    assert ForwardModel.from_dict(d) == fm
    assert ForwardModel.from_dict(json.loads(json.dumps(d))) == fm
    names = {f.name for f in dataclasses.fields(DatasetConfig)}
    config = DatasetConfig(n=10, **{k: getattr(fm, k) for k in (*OPTICS_KEYS, "numerics", *NOISE_KEYS)})
    stored = config.to_dict()
    assert set(d) <= names and {k: stored[k] for k in d} == d
    assert set(stored) - set(d) == {"n", "seed", "split_fractions", "seidel_range_rad", "snr_db_range",
                                    "translation_px", "shard_size"}
    assert ForwardModel.from_dict(stored) == fm == config.forward_model


def test_from_dict_reads_a_checkpoints_optics_and_leaves_the_rest_at_the_defaults():
    assert ForwardModel.from_dict({"pixels_per_lambda_f_over_d": 2.0}) == ForwardModel(pixels_per_lambda_f_over_d=2.0)
    assert ForwardModel.from_dict({}) == ForwardModel()
    fm = ForwardModel(read_noise_e=4.0)
    assert ForwardModel.from_dict(fm) is fm
    assert ForwardModel.from_dict(DatasetConfig(n=10, read_noise_e=4.0)) == fm


def test_effective_read_noise_and_detector():
    assert ForwardModel(read_noise_e=3.0).effective_read_noise_e == 3.0
    fm = ForwardModel(read_noise_e=3.0, adc=(2.0, 12, 100.0))
    assert fm.effective_read_noise_e == pytest.approx(np.sqrt(9.0 + 4.0 / 12.0))
    assert fm.effective_read_noise_e == pytest.approx(DatasetConfig(n=10, adc=fm.adc).effective_read_noise_e)
    assert ForwardModel(read_noise_e_range=(1.0, 2.0)).effective_read_noise_e is None
    assert fm.detector().gain is not None and ForwardModel().detector().gain is None


@pytest.mark.parametrize("kwargs, name", [
    ({"pixels_per_lambda_f_over_d": 0.0}, "pixels_per_lambda_f_over_d"), ({"w0_over_r": -1.0}, "w0_over_r"),
    ({"window": 3}, "window"), ({"window": 32.0}, "window"), ({"stop": "no"}, "stop"),
    ({"numerics": {"pupil_samples": 96}}, "numerics"), ({"background_e": -1.0}, "background_e"),
    ({"read_noise_e": float("nan")}, "read_noise_e"), ({"adc": (2.0, 30, 0.0)}, "adc.bits"),
    ({"read_noise_e_range": (3.0, 1.0)}, "read_noise_e_range"),
])
def test_bad_values_are_refused_naming_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ForwardModel(**kwargs)


def test_it_is_frozen_and_hashable():
    fm = ForwardModel(adc=[2.0, 12, 100.0])
    assert fm.adc == (2.0, 12, 100.0) and hash(fm) == hash(ForwardModel(adc=(2.0, 12, 100.0)))
    with pytest.raises(dataclasses.FrozenInstanceError):
        fm.window = 16


def test_spot_model_equals_the_directly_built_model():
    fm = ForwardModel(pixels_per_lambda_f_over_d=2.0, w0_over_r=0.5, window=16, numerics=Numerics(pupil_samples=64))
    model = fm.spot_model()
    direct = SpotModel(2.0, 0.5, window=16, stop=False, numerics=Numerics(pupil_samples=64))
    assert (model.p, model.w0_over_r, model.window, model.stop, model.numerics) == \
        (direct.p, direct.w0_over_r, direct.window, direct.stop, direct.numerics)
    rng = np.random.default_rng(0)
    seidel = rng.uniform(-1.0, 1.0, (3, 5))
    centres = 7.5 + rng.uniform(-1.0, 1.0, (3, 2))
    assert np.array_equal(model(seidel, centres, azimuth_rad=[0.0, 0.3, 2.0]),
                          direct(seidel, centres, azimuth_rad=[0.0, 0.3, 2.0]))


def test_the_bound_takes_a_forward_model():
    from estimator.bound import crlb

    fm = ForwardModel(pixels_per_lambda_f_over_d=2.0, window=16, numerics=Numerics(pupil_samples=64))
    seidel, centres = np.array([[0.5, -0.3, 0.2, 0.1, 0.0]]), np.array([[7.2, 7.9]])
    a = crlb(seidel, centres, 1e4, 2.0, 3.0, model=fm)
    b = crlb(seidel, centres, 1e4, 2.0, 3.0, pixels_per_lambda_f_over_d=2.0, window=16,
             numerics=Numerics(pupil_samples=64))
    assert np.array_equal(a.covariance, b.covariance)


def test_window_frame_seidel_lives_beside_the_seidel_coefficients():
    import estimator.base
    from simulator.optics import pupil

    assert estimator.base.window_frame_seidel is pupil.window_frame_seidel
    assert estimator.base.validate_azimuth is pupil.validate_azimuth
    s = np.array([[1.0, 2.0, 3.0, 4.0, 5.0]])
    out = pupil.window_frame_seidel(s, np.pi)
    # the rotated coefficients at azimuth pi equal the window-frame ones at azimuth 0
    assert np.allclose(pupil.seidel_coefficients(out, np.zeros(1)), pupil.seidel_coefficients(s, np.full(1, np.pi)))
    for path in (ROOT / "simulator").rglob("*.py"):
        assert "from estimator.base import window_frame_seidel" not in path.read_text(), path


def test_scene_noise_is_the_detector_models_effective_read_noise():
    """The one derivation of a scene's per-pixel Gaussian noise (background level; read noise plus the ADC's
    quantisation from the detector model's moments), used by the spacing bench and dataset-from-campaign."""
    import math

    from simulator.optics.forward import effective_read_noise, scene_noise
    from simulator.scene import load_scene

    root = Path(__file__).resolve().parents[2]
    scene = load_scene(root / "scenes" / "wedge-49px.toml")  # background 20 e-/px, read 5 e-, ADC gain 5 e-/ADU
    background, read = scene_noise(scene)
    assert background == 20.0
    assert read == pytest.approx(math.sqrt(5.0 ** 2 + 5.0 ** 2 / 12.0), rel=1e-15)
    assert read == effective_read_noise(5.0, (5.0, scene.detector.adc.bit_depth, scene.detector.adc.offset_adu))
