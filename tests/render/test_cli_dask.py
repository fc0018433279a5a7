"""``doublespot render --scheduler`` / ``--dask-workers``: a real Dask cluster on 127.0.0.1 writes the same
files and manifest as one process, and resumes."""
from __future__ import annotations

from pathlib import Path

import distributed  # noqa: F401  (a declared test dependency: its absence is an error, not a skip)
import pytest
from render_helpers import SCENE_49, SMALL

from simulator.campaign import verify_campaign
from simulator.campaign.manifest import file_sha256
from simulator.cli import main


def _render(out: Path, *extra: str) -> list[str]:
    overrides = [arg for item in SMALL for arg in ("--set", item)]
    return ["render", str(SCENE_49), "--out", str(out), "--quiet", *overrides, *extra]


def _folder(folder: Path) -> dict[str, str]:
    return {p.name: file_sha256(p) for p in sorted(folder.iterdir()) if p.name.startswith(("frame_", "manifest"))}


@pytest.fixture(scope="module")
def one_process(tmp_path_factory) -> dict[str, str]:
    out = tmp_path_factory.mktemp("one-process")
    assert main(_render(out, "--frames", "3")) == 0
    return _folder(out)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_existing_scheduler_renders_and_resumes_byte_identically(tmp_path, one_process):
    from distributed import LocalCluster

    out = tmp_path / "cluster"
    with LocalCluster(n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        assert main(_render(out, "--frames", "2", "--scheduler", address)) == 0
        (out / "frame_000001.exr").unlink()  # lost: redone; frame 2 is new
        assert main(_render(out, "--frames", "3", "--scheduler", address)) == 0
    assert verify_campaign(out) == {}
    assert _folder(out) == one_process and len(one_process) == 4


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_local_dask_cluster_matches_one_process(tmp_path, one_process):
    out = tmp_path / "local"
    assert main(_render(out, "--frames", "3", "--dask-workers", "2")) == 0
    assert _folder(out) == one_process
