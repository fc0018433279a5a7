"""scripts/net_symmetry_check.py: its eight window maps are exact symmetries of the spot model."""
from __future__ import annotations

import numpy as np
import pytest
from script_module import load_script

from simulator.optics import SpotModel


@pytest.fixture(scope="module")
def sym():
    return load_script("net_symmetry_check")


def _forward_point(p: np.ndarray, mirror_x: bool, mirror_y: bool, swap: bool, size: int) -> np.ndarray:
    out = p[:, ::-1].copy() if swap else p.copy()
    if mirror_x:
        out[:, 0] = size - 1 - out[:, 0]
    if mirror_y:
        out[:, 1] = size - 1 - out[:, 1]
    return out


def test_each_map_is_the_spot_at_the_mapped_azimuth_and_position(sym):
    model = SpotModel(1.5, 0.4, window=32)
    rng = np.random.default_rng(3)
    seidel = rng.uniform(-3.0, 3.0, (3, 5))
    centres = rng.uniform(12.0, 19.0, (3, 2))
    phi = rng.uniform(-3.0, 3.0, 3)
    windows = model(seidel, centres, phi)
    assert len(set(sym.MAPS)) == 8
    for mp in sym.MAPS:
        mapped, azimuth = sym.transform(windows, phi, *mp)
        moved = _forward_point(centres, *mp, size=32)
        # the same field-frame prior at the mapped azimuth and position renders the mapped window
        np.testing.assert_allclose(mapped, model(seidel, moved, azimuth), rtol=0, atol=1e-5 * windows.max())  # float32 rounding
        # and a position found on the mapped window maps back exactly
        np.testing.assert_allclose(sym.untransform(moved, 32, *mp), centres, rtol=0, atol=1e-12)
    # the maps are not all the identity: a window with coma is not symmetric under them
    assert np.abs(sym.transform(windows, phi, True, False, False)[0] - windows).max() > 1e-3 * windows.max()
