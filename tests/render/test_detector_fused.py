"""The fused detector path gives the bytes of the stages run one by one, for every combination of stages."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from simulator.detector import Adc, Background, DetectorNoise, FullWell, Gain, ReadNoise, ShotNoise
from simulator.render.detector import apply_detector, staged_detector
from simulator.render.shot import flat_max_count, flat_poisson


def _frame(seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    expected, lit = np.zeros((48, 64)), np.zeros((48, 64), bool)
    for y0, x0 in ((5, 7), (20, 30), (30, 50)):  # the last window is clipped at the right edge
        window = rng.gamma(2.0, 3.0e3, (16, 16)) * (rng.random((16, 16)) > 0.2)
        expected[y0:y0 + 16, x0:x0 + 16] += window[:, : 64 - x0]
        lit[y0:y0 + 16, x0:x0 + 16] = True
    return expected, lit


@pytest.mark.parametrize("level, full_well, read, gain, adc", list(itertools.product(
    [None, 0.0, 20.0, 2500.0], [None, 1.0e9, 1.0e4, 30.0], [None, 0.0, 5.0], [None, (5.0, 100.0)], [None, 12])))
def test_fused_detector_matches_the_staged_one_bit_for_bit(level, full_well, read, gain, adc):
    noise = DetectorNoise(background=None if level is None else Background(level), shot=ShotNoise(),
                          full_well=None if full_well is None else FullWell(full_well),
                          read=None if read is None else ReadNoise(read),
                          gain=None if gain is None else Gain(*gain), adc=None if adc is None else Adc(adc))
    expected, lit = _frame()
    fused = apply_detector(noise, expected, lit, np.random.default_rng(17))
    staged = staged_detector(noise, expected, lit, np.random.default_rng(17))
    assert fused.dtype == np.float32 and np.array_equal(fused.view(np.uint32), staged.view(np.uint32))


def test_float32_flat_counts_are_the_float64_ones():
    for level in (0.0, 0.3, 20.0, 9.9e3):
        a = flat_poisson(level, 20_000, np.random.default_rng(5))
        b = flat_poisson(level, 20_000, np.random.default_rng(5), dtype=np.float32)
        assert b.dtype == np.float32 and np.array_equal(a, b) and a.max() <= flat_max_count(level)
    with pytest.raises(ValueError, match="dtype"):
        flat_poisson(1.0, 4, np.random.default_rng(0), dtype=np.int64)
