"""Each shipped network checkpoint keeps the accuracy recorded for it on a committed 200-spot fixture.

The fixtures and the recorded values are written by ``python scripts/pin_checkpoints.py``; a checkpoint that
is replaced on purpose is pinned again by rerunning it.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

import estimator
from estimator.net.estimator import CHECKPOINT_DIR, DEFAULT_CHECKPOINTS

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
PINS = json.loads((FIXTURES / "pinned-accuracy.json").read_text())


@pytest.mark.parametrize("name", sorted(PINS["estimators"]))
def test_shipped_checkpoint_keeps_its_pinned_accuracy(name):
    pin = PINS["estimators"][name]
    path = CHECKPOINT_DIR / pin["checkpoint"]
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    assert digest == pin["sha256"], (f"{path} changed since it was pinned; if on purpose, rerun "
                                     "`python scripts/pin_checkpoints.py`")
    with np.load(FIXTURES / PINS["fixtures"][pin["fixture"]]) as f:
        data = {k: f[k] for k in f.files}
    assert data["windows"].shape == (PINS["n"], 32, 32)
    est = estimator.get(pin.get("estimator", name), checkpoint=path)
    res = est.estimate(data["windows"], data["seidel"], azimuth_rad=data.get("azimuth_rad"))
    rmse = float(np.sqrt(np.mean(((res.xy - data["truth_xy"]) ** 2).sum(axis=1))))
    assert abs(rmse / pin["rmse_px"] - 1) <= PINS["tolerance_relative"], (name, rmse, pin["rmse_px"])
    # the recorded figure is an honest one: not below the bound of the same spots
    assert pin["rmse_over_crlb"] >= 0.95


def test_every_shipped_network_is_pinned():
    """Every shipped file is pinned, the registered names' defaults under their names."""
    assert {pin["checkpoint"] for pin in PINS["estimators"].values()} == {p.name for p in CHECKPOINT_DIR.glob("*.pt")}
    for name, path in DEFAULT_CHECKPOINTS.items():
        assert name in estimator.names() and PINS["estimators"][name]["checkpoint"] == path.name
