"""A campaign spread over a local Dask cluster writes the same bytes as a serial run."""
from __future__ import annotations

import distributed  # noqa: F401  (a declared test dependency: its absence is an error, not a skip)
import pytest
from campaign_helpers import SCENE_HASH, SEED, fingerprint

from simulator.campaign import run_campaign
from simulator.campaign.cluster import dask_executor
from simulator.campaign.synthetic import GaussianSpotFrames


def test_dask_local_cluster_matches_serial(tmp_path):
    render = GaussianSpotFrames(seed=SEED, shape=(32, 32))
    kwargs = {"scene_hash": SCENE_HASH, "seed": SEED, "progress": False}
    run_campaign(render, 3, tmp_path / "serial", **kwargs)
    with dask_executor(n_workers=2) as executor:
        summary = run_campaign(render, 3, tmp_path / "dask", executor=executor, **kwargs)
    assert summary.rendered == (0, 1, 2)
    reference = fingerprint(tmp_path / "serial")
    assert len(reference) == 3 and fingerprint(tmp_path / "dask") == reference
    assert (tmp_path / "dask" / "manifest.json").read_bytes() == (tmp_path / "serial" / "manifest.json").read_bytes()


def test_dask_executor_refuses_bad_size():
    with pytest.raises(ValueError, match="n_workers"):
        with dask_executor(n_workers=0):
            pass
