"""Fixtures of the reliability suite: a tiny data set, a finished training run and a 3-frame campaign,
each made once per session by the commands themselves (copy them before changing them)."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)

from reliability_helpers import SCENE_49, TRAIN_ARGS  # noqa: E402

from simulator.cli import main  # noqa: E402


@pytest.fixture(scope="session")
def dataset(tmp_path_factory) -> Path:
    """A finished 30-spot data set (train 22 in shards of 8, 8 and 6, val 4, test 4); copy it before changing it."""
    out = tmp_path_factory.mktemp("reliability-data") / "ds30"
    assert main(["dataset", "--n", "30", "--seed", "1", "--shard-size", "8", "--out", str(out), "--no-progress"]) == 0
    return out


@pytest.fixture(scope="session")
def other_dataset(tmp_path_factory) -> Path:
    """Another finished data set (seed 2), for resuming a run on the wrong data."""
    out = tmp_path_factory.mktemp("reliability-data") / "ds30-seed2"
    assert main(["dataset", "--n", "30", "--seed", "2", "--shard-size", "8", "--out", str(out), "--no-progress"]) == 0
    return out


@pytest.fixture(scope="session")
def finished_run(dataset, tmp_path_factory) -> Path:
    """A one-epoch training run on :func:`dataset` (last.pt, best.pt, train_log.jsonl, curves.png)."""
    out = tmp_path_factory.mktemp("reliability-run") / "run"
    assert main(["train", "--data", str(dataset), "--out", str(out), *TRAIN_ARGS]) == 0
    return out


@pytest.fixture(scope="session")
def campaign(tmp_path_factory) -> Path:
    """Three frames of the 49 px bench, rendered by the render command; copy it before changing it."""
    out = tmp_path_factory.mktemp("reliability-campaign") / "w49"
    assert main(["render", str(SCENE_49), "--frames", "3", "--out", str(out), "--quiet"]) == 0
    return out
