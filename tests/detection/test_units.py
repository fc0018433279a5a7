"""Frame units: ADU to photo-electrons, saturation levels, and detection that does not depend on the unit."""
from __future__ import annotations

import numpy as np
import pytest
from detection_frames import SCENES, simple_frame

from simulator.detection import adu_to_electrons, detect_spots, frame_to_electrons, params_from_scene
from simulator.detection.config import saturation_of_scene
from simulator.detector import electrons_to_adu
from simulator.scene import load_scene


def test_adu_to_electrons_inverts_the_gain_stage():
    electrons = np.random.default_rng(41).uniform(-20.0, 2e4, (64, 64))
    adu = electrons_to_adu(electrons, 5.0, 100.0)
    np.testing.assert_allclose(adu_to_electrons(adu, 5.0, 100.0), electrons, rtol=0, atol=1e-9)
    scene = load_scene(SCENES / "wedge-49px.toml")
    np.testing.assert_allclose(frame_to_electrons(adu, scene), electrons, rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="gain_e_per_adu"):
        adu_to_electrons(adu, 0.0)
    with pytest.raises(ValueError, match="offset_adu"):
        adu_to_electrons(adu, 1.0, -1.0)


def test_detection_is_the_same_in_adu_and_electrons():
    scene = load_scene(SCENES / "wedge-49px.toml")
    frame_e = simple_frame((2048, 2048), [[600.3, 700.6], [649.4, 700.8]], 7e4, np.random.default_rng(42),
                           seidel=[1.0, 1.0, 0.13, 0.26, 0.02]).astype(np.float64)
    frame_adu = electrons_to_adu(frame_e, 5.0, 100.0)
    in_e = detect_spots(frame_e, params_from_scene(scene, unit="e"))
    in_adu = detect_spots(frame_adu, params_from_scene(scene, unit="adu"))
    assert [s.path for s in in_e.spots] == [s.path for s in in_adu.spots]
    assert sorted(s.path for s in in_e.spots) == ["front", "rear"]
    np.testing.assert_allclose(in_adu.positions, in_e.positions, rtol=0, atol=1e-6)
    np.testing.assert_allclose([s.flux * 5.0 for s in in_adu.spots], [s.flux for s in in_e.spots], rtol=1e-6)


def test_saturation_level_is_the_lower_of_adc_top_code_and_full_well():
    scene = load_scene(SCENES / "wedge-49px.toml")
    assert saturation_of_scene(scene, "adu") == (4095.0, 0.0)
    assert saturation_of_scene(scene, "e") == ((4095.0 - 100.0) * 5.0, 0.0)
    small_well = load_scene(SCENES / "wedge-49px.toml", {"detector.adc.full_well_e": 1e4})
    assert saturation_of_scene(small_well, "adu") == (1e4 / 5.0 + 100.0, 3.0)
    assert saturation_of_scene(small_well, "e") == (1e4, 15.0)
