"""A killed driver takes its workers along; only provable frames are adopted; foreign files are never touched."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import OpenEXR
import pytest
from campaign_helpers import SCENE_HASH, SEED, LoggedFrames, descendants, fingerprint, session_members

from simulator.campaign import (
    CampaignLockedError,
    ForeignFileError,
    LeaseLostError,
    run_campaign,
    verify_campaign,
)
from simulator.campaign.lease import LOCK_NAME, STALE_S, check_lease, hold_folder
from simulator.campaign.synthetic import GaussianSpotFrames
from simulator.io import FrameFormatError, atomic_write_bytes, read_frame, remove_partials
from simulator.io.atomic import is_partial_name

HELPERS = str(Path(__file__).resolve().parent)
SMALL = GaussianSpotFrames(seed=SEED, shape=(32, 32))


def _run(render, folder, n=4, start=0, **kwargs):
    return run_campaign(render, n, folder, start, scene_hash=SCENE_HASH, seed=SEED, progress=False, **kwargs)


def _contents(folder: Path) -> dict[str, bytes | None]:
    """Every entry but the lock file, with its bytes (``None`` for a folder)."""
    return {p.name: p.read_bytes() if p.is_file() else None for p in sorted(folder.iterdir())
            if p.name != LOCK_NAME}


@pytest.fixture
def reference(tmp_path_factory):
    folder = tmp_path_factory.mktemp("reference")
    _run(SMALL, folder, n=16)
    return folder


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigkilled_driver_leaves_no_process_and_resume_is_byte_identical(tmp_path, reference):
    out = tmp_path / "out"
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {HELPERS!r})
        from campaign_helpers import SCENE_HASH, SEED, SlowFrames
        from simulator.campaign import run_campaign
        run_campaign(SlowFrames(0.5), 16, {str(out)!r}, workers=2, scene_hash=SCENE_HASH, seed=SEED,
                     progress=False)
    """)
    driver = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while len(list(out.glob("frame_*.exr"))) < 2:
            assert driver.poll() is None, driver.stdout.read().decode()
            assert time.monotonic() < deadline, "the driver wrote no frame in 120 s"
            time.sleep(0.02)
        workers = descendants(driver.pid)
        assert len(workers) >= 2  # two pool workers (and the resource tracker)
        os.kill(driver.pid, signal.SIGKILL)
        killed = time.monotonic()
        # Nothing holds the driver's stdout any more: EOF comes at once, not when the workers finish.
        driver.communicate(timeout=5)
        while session_members(driver.pid) and time.monotonic() - killed < 5:
            time.sleep(0.05)
        alive = session_members(driver.pid)
        assert alive == set(), f"processes of the killed render are still alive: {alive} of {workers}"
        left = _contents(out)
        time.sleep(1.0)  # a surviving worker would finish its 0.5 s frame and rename it into place
        assert _contents(out) == left
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
            driver.wait()
    summary = _run(SMALL, out, n=16)
    # A frame renamed into place just before the kill, but not yet in the manifest, is adopted (sealed).
    assert summary.rendered and len(summary.skipped) + len(summary.adopted) >= 2
    assert fingerprint(out) == fingerprint(reference)
    assert (out / "manifest.json").read_bytes() == (reference / "manifest.json").read_bytes()
    assert not any(is_partial_name(p.name) for p in out.iterdir())


def test_lease_is_checked_before_a_frame_is_renamed_into_place(tmp_path):
    target = tmp_path / "frame_000000.exr"
    with hold_folder(tmp_path) as token:
        check_lease(tmp_path, token)
        with pytest.raises(LeaseLostError, match="no longer holds"):
            check_lease(tmp_path, token.replace(token.split()[1], "1", 1) + "x")
        with pytest.raises(CampaignLockedError, match=f"PID {os.getpid()}") as refused:
            with hold_folder(tmp_path):
                pass
        assert isinstance(refused.value, OSError) and isinstance(refused.value, RuntimeError)
    # The run is over: its token is gone, so a late worker of it writes nothing.
    with pytest.raises(LeaseLostError):
        check_lease(tmp_path, token)
    # A dead driver's token (the lock file still names it, nobody holds the lock).
    (tmp_path / LOCK_NAME).write_text(token + "\n")
    with pytest.raises(LeaseLostError, match="died"):
        atomic_write_bytes(target, b"frame", before_replace=lambda tmp: check_lease(tmp_path, token, tmp))
    assert sorted(p.name for p in tmp_path.iterdir()) == [LOCK_NAME]
    # On another host: a lock refreshed within STALE_S (on the file system's clock) is alive.
    remote = "another-host 4242 0123abcd"
    (tmp_path / LOCK_NAME).write_text(remote + "\n")
    written = tmp_path / "written"
    written.write_bytes(b"")
    check_lease(tmp_path, remote, written)
    now = os.stat(written).st_mtime
    os.utime(tmp_path / LOCK_NAME, (now - STALE_S - 5, now - STALE_S - 5))
    with pytest.raises(LeaseLostError, match="not refreshed"):
        check_lease(tmp_path, remote, written)


def _corrupt_pixel(path: Path) -> None:
    """Flip one mantissa bit of the last pixel of an uncompressed frame: it still decodes."""
    data = bytearray(path.read_bytes())
    data[-2] ^= 0x01
    path.write_bytes(bytes(data))


def test_unrecorded_frames_adopted_only_when_their_seal_holds(tmp_path, reference):
    out = tmp_path / "out"
    kwargs = {"compression": "NONE"}
    _run(SMALL, out, **kwargs)
    (out / "manifest.json").unlink()
    _corrupt_pixel(out / "frame_000001.exr")
    with pytest.raises(FrameFormatError, match="seal"):
        read_frame(out / "frame_000001.exr")
    # A frame written before seals existed (same pixels and truth, no checksum attribute).
    image, truth = read_frame(out / "frame_000002.exr")
    header = {"compression": OpenEXR.NO_COMPRESSION, "type": OpenEXR.scanlineimage,
              "doublespot_truth": json.dumps(truth, sort_keys=True, separators=(",", ":"))}
    OpenEXR.File(header, {"Y": image}).write(str(out / "frame_000002.exr"))

    log_dir = tmp_path / "log"
    log_dir.mkdir()
    logged = LoggedFrames(log_dir, inner=SMALL)
    summary = _run(logged, out, **kwargs)
    assert summary.adopted == (0, 3) and summary.redone == (1, 2) and logged.rendered() == [1, 2]
    assert verify_campaign(out) == {}
    clean = tmp_path / "clean"
    _run(SMALL, clean, **kwargs)
    assert fingerprint(out) == fingerprint(clean)


def _foreign_exr(path: Path) -> None:
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {"Y": np.ones((8, 8), np.float32)}).write(str(path))


@pytest.mark.parametrize("with_manifest", [False, True])
@pytest.mark.parametrize("kind", ["foreign-exr", "user-file", "folder"])
def test_file_the_campaign_did_not_write_is_refused_and_kept(tmp_path, kind, with_manifest):
    out = tmp_path / "out"
    out.mkdir()
    if with_manifest:
        _run(SMALL, out, n=2)
    victim = out / "frame_000002.exr"
    if kind == "foreign-exr":
        _foreign_exr(victim)
    elif kind == "user-file":
        victim.write_text("my notes, not a frame\n")
    else:
        victim.mkdir()
    before = _contents(out)
    with pytest.raises(ForeignFileError, match="frame_000002.exr") as refused:
        _run(SMALL, out, n=4)
    assert "\n" not in str(refused.value) and isinstance(refused.value, OSError)
    assert _contents(out) == before


def test_only_the_projects_own_temporary_files_are_cleaned_up(tmp_path, reference):
    out = tmp_path / "out"
    out.mkdir()
    keep = {".my.old.partial": b"user data", ".frame_000001.exr.abc123.partial": b"older version's",
            ".doublespot-.partial": b"no target"}
    for name, data in keep.items():
        (out / name).write_bytes(data)
    (out / ".doublespot-frame_000001.exr.k2j4_x.partial").write_bytes(b"interrupted write")
    summary = _run(SMALL, out, n=16)
    assert summary.partials_removed == ("frame_000001.exr",)
    assert {name: (out / name).read_bytes() for name in keep} == keep
    assert not (out / ".doublespot-frame_000001.exr.k2j4_x.partial").exists()
    assert remove_partials(out) == []
    assert fingerprint(out) == fingerprint(reference)
