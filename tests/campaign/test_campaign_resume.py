"""Campaign resume: interrupted, corrupt, partial and foreign files are handled without losing data."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest
from campaign_helpers import SCENE_HASH, SEED, LoggedFrames, fingerprint

from simulator.campaign import CampaignMismatchError, run_campaign, verify_campaign
from simulator.campaign.synthetic import GaussianSpotFrames
from simulator.io import read_frame


def _run(render, folder, n=5, start=0, **kwargs):
    kwargs.setdefault("scene_hash", SCENE_HASH)
    kwargs.setdefault("seed", SEED)
    return run_campaign(render, n, folder, start, progress=False, **kwargs)


@pytest.fixture
def reference(tmp_path_factory):
    """Fingerprint of a clean, uninterrupted 5-frame campaign."""
    folder = tmp_path_factory.mktemp("reference")
    _run(GaussianSpotFrames(seed=SEED), folder)
    return fingerprint(folder)


def _logged(tmp_path, name, fail_at=None):
    log = tmp_path / name
    log.mkdir()
    return LoggedFrames(log, fail_at=fail_at)


def test_interrupted_campaign_resumes_without_rerendering(tmp_path, reference):
    out = tmp_path / "out"
    first = _logged(tmp_path, "log1", fail_at=3)
    with pytest.raises(RuntimeError, match="frame 3"):
        _run(first, out)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "interrupted" and manifest["n_done"] == 3 and manifest["n_frames"] == 5
    assert sorted(manifest["frames"]) == [f"frame_{i:06d}.exr" for i in range(3)]

    second = _logged(tmp_path, "log2")
    summary = _run(second, out)
    assert second.rendered() == [3, 4]
    assert summary.skipped == (0, 1, 2) and summary.rendered == (3, 4) and summary.redone == ()
    assert fingerprint(out) == reference
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"
    assert verify_campaign(out) == {}


def test_truth_carries_campaign_identity_and_exact_positions(tmp_path):
    render = GaussianSpotFrames(seed=SEED)
    _run(render, tmp_path, n=2, start=7)
    image, truth = read_frame(tmp_path / "frame_000008.exr")
    expected_image, expected_truth = render(8)
    assert (image == expected_image).all()
    assert truth["frame_index"] == 8 and truth["seed"] == SEED and truth["scene_hash"] == SCENE_HASH
    assert truth["spots"] == expected_truth["spots"]


def test_corrupt_frame_detected_and_redone(tmp_path, reference):
    _run(GaussianSpotFrames(seed=SEED), tmp_path)
    victim = tmp_path / "frame_000002.exr"
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    assert verify_campaign(tmp_path) == {"frame_000002.exr": "sha256 mismatch"}

    log = _logged(tmp_path, "log")
    summary = _run(log, tmp_path)
    assert log.rendered() == [2] and summary.redone == (2,)
    assert fingerprint(tmp_path) == reference


def test_truncated_unrecorded_frame_and_leftover_partial_are_redone(tmp_path, reference):
    """A killed run leaves a partial temp file; an unrecorded truncated frame must not be trusted."""
    out = tmp_path / "out"
    script = textwrap.dedent(f"""
        import os
        from simulator.campaign import run_campaign
        from simulator.campaign.synthetic import GaussianSpotFrames
        real_replace = os.replace
        def replace(src, dst):
            if str(dst).endswith("frame_000002.exr"):
                os._exit(3)
            real_replace(src, dst)
        os.replace = replace
        run_campaign(GaussianSpotFrames(seed={SEED}), 5, {str(out)!r}, scene_hash={SCENE_HASH!r},
                     seed={SEED}, progress=False)
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=120)
    assert result.returncode == 3, result.stderr.decode()
    assert not (out / "frame_000002.exr").exists()
    assert any(p.name.endswith(".partial") for p in out.iterdir())
    frame1 = (out / "frame_000001.exr").read_bytes()
    (out / "frame_000003.exr").write_bytes(frame1[: len(frame1) // 3])

    log = _logged(tmp_path, "log")
    summary = _run(log, out)
    assert log.rendered() == [2, 3, 4]
    assert summary.skipped == (0, 1) and summary.redone == (2, 3)
    assert summary.partials_removed == ("frame_000002.exr",)
    assert not any(p.name.endswith(".partial") for p in out.iterdir())
    assert fingerprint(out) == reference


def test_complete_unrecorded_frame_is_adopted(tmp_path, reference):
    _run(GaussianSpotFrames(seed=SEED), tmp_path)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    del manifest["frames"]["frame_000004.exr"]
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    log = _logged(tmp_path, "log")
    summary = _run(log, tmp_path)
    assert log.rendered() == [] and summary.adopted == (4,)
    assert verify_campaign(tmp_path) == {} and fingerprint(tmp_path) == reference


@pytest.mark.parametrize("other", [{"scene_hash": "another-scene"}, {"seed": SEED + 1},
                                   {"compression": "PIZ"}])
def test_other_campaign_in_folder_refused_and_nothing_lost(tmp_path, other):
    out = tmp_path / "out"
    _run(GaussianSpotFrames(seed=SEED), out, n=3)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    log = _logged(tmp_path, "log")
    with pytest.raises(CampaignMismatchError, match="another campaign"):
        _run(log, out, n=5, **other)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert log.rendered() == []


def test_foreign_frame_without_manifest_refused(tmp_path):
    _run(GaussianSpotFrames(seed=SEED), tmp_path, n=2, scene_hash="another-scene")
    (tmp_path / "manifest.json").unlink()
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    with pytest.raises(CampaignMismatchError, match="another campaign"):
        _run(GaussianSpotFrames(seed=SEED), tmp_path, n=2)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


@pytest.mark.parametrize("kwargs, match", [
    ({"n_frames": -1}, "n_frames"), ({"start": 999_999, "n_frames": 2}, "1000000"),
    ({"workers": 0}, "workers"), ({"seed": -3}, "seed"), ({"scene_hash": ""}, "scene_hash"),
    ({"compression": "DWAB"}, "lossy"), ({"mp_context": "fork"}, "mp_context"), ({"channel": ""}, "channel"),
])
def test_bad_arguments_refused(tmp_path, kwargs, match):
    args = {"n_frames": 1, "scene_hash": SCENE_HASH, "seed": SEED, **kwargs}
    with pytest.raises(ValueError, match=match):
        run_campaign(GaussianSpotFrames(seed=SEED), out_dir=tmp_path / "out", progress=False, **args)
    assert not (tmp_path / "out").exists()
