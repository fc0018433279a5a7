"""Frame i is the same file whatever order, worker count or engine renders it."""
from __future__ import annotations

import json

import numpy as np
import pytest
from campaign_helpers import SCENE_HASH, SEED, LoggedFrames, fingerprint

from simulator.campaign import frame_rng, run_campaign, verify_campaign
from simulator.campaign.synthetic import GaussianSpotFrames

N = 5


def _run(render, folder, n=N, start=0, **kwargs):
    return run_campaign(render, n, folder, start, scene_hash=SCENE_HASH, seed=SEED, progress=False, **kwargs)


def test_frame_rng_depends_only_on_seed_and_index():
    a = frame_rng(SEED, 3).standard_normal(8)
    frame_rng(SEED, 4).standard_normal(1000)
    assert np.array_equal(frame_rng(SEED, 3).standard_normal(8), a)
    assert not np.array_equal(frame_rng(SEED, 4).standard_normal(8), a)
    assert not np.array_equal(frame_rng(SEED + 1, 3).standard_normal(8), a)
    with pytest.raises(ValueError, match="index"):
        frame_rng(SEED, -1)


def test_serial_pool_and_reversed_chunks_give_identical_files(tmp_path):
    render = GaussianSpotFrames(seed=SEED)
    serial, pool, chunks = tmp_path / "serial", tmp_path / "pool", tmp_path / "chunks"
    _run(render, serial)
    _run(render, pool, workers=2)
    _run(render, chunks, n=2, start=3)
    _run(render, chunks, n=3, start=0)
    reference = fingerprint(serial)
    assert len(reference) == N
    assert fingerprint(pool) == reference
    assert fingerprint(chunks) == reference
    manifests = [json.loads((d / "manifest.json").read_text()) for d in (serial, pool, chunks)]
    assert manifests[0] == manifests[1] == manifests[2]
    assert manifests[2]["requested"] == [[0, N]] and manifests[2]["status"] == "complete"


def test_pool_failure_keeps_finished_frames_and_resumes(tmp_path):
    out, log_dir = tmp_path / "out", tmp_path / "log"
    log_dir.mkdir()
    with pytest.raises(RuntimeError, match="frame 2"):
        _run(LoggedFrames(log_dir, fail_at=2), out, workers=2)
    recorded = json.loads((out / "manifest.json").read_text())
    assert recorded["status"] == "interrupted" and "frame_000002.exr" not in recorded["frames"]
    assert verify_campaign(out).keys() >= {"frame_000002.exr"}
    done_before = {v["index"] for v in recorded["frames"].values()}

    summary = _run(GaussianSpotFrames(seed=SEED), out)
    assert set(summary.skipped) == done_before and 2 in summary.rendered
    assert set(summary.skipped) | set(summary.adopted) | set(summary.rendered) == set(range(N))
    reference = tmp_path / "reference"
    _run(GaussianSpotFrames(seed=SEED), reference)
    assert fingerprint(out) == fingerprint(reference)


def test_serial_failure_records_the_frame_being_written(tmp_path):
    """One process writes frame i in a writer thread while frame i + 1 renders: when the render of frame 3
    fails, frames 0 to 2 (frame 2 still being written) are on disk and in the manifest, nothing else, and
    the resumed campaign is the uninterrupted one, byte for byte."""
    out, log_dir = tmp_path / "out", tmp_path / "log"
    log_dir.mkdir()
    with pytest.raises(RuntimeError, match="frame 3"):
        _run(LoggedFrames(log_dir, fail_at=3), out)
    recorded = json.loads((out / "manifest.json").read_text())
    assert recorded["status"] == "interrupted"
    assert sorted(v["index"] for v in recorded["frames"].values()) == [0, 1, 2]
    assert sorted(p.name for p in out.glob("frame_*.exr")) == [f"frame_00000{i}.exr" for i in range(3)]
    summary = _run(GaussianSpotFrames(seed=SEED), out)
    assert set(summary.skipped) == {0, 1, 2} and set(summary.rendered) == {3, 4}
    reference = tmp_path / "reference"
    _run(GaussianSpotFrames(seed=SEED), reference)
    assert fingerprint(out) == fingerprint(reference)


def test_a_signal_while_the_pool_starts_is_the_error_reported(tmp_path, monkeypatch):
    """A signal that interrupts the process pool's start (the CLI turns SIGTERM into an exception) can
    leave the pool unable to shut down cleanly (CPython then raises "cannot join thread before it is
    started"); the campaign reports the signal's exception, not that RuntimeError, and the folder is
    marked interrupted."""
    import concurrent.futures as cf

    def interrupted_submit(self, *args, **kwargs):
        raise KeyboardInterrupt

    def failing_shutdown(self, *args, **kwargs):
        raise RuntimeError("cannot join thread before it is started")

    monkeypatch.setattr(cf.ProcessPoolExecutor, "submit", interrupted_submit)
    monkeypatch.setattr(cf.ProcessPoolExecutor, "shutdown", failing_shutdown)
    with pytest.raises(KeyboardInterrupt):
        _run(GaussianSpotFrames(seed=SEED), tmp_path / "out", workers=2)
    assert json.loads((tmp_path / "out" / "manifest.json").read_text())["status"] == "interrupted"
