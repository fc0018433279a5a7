"""``doublespot render``'s expected failures are one line and exit 2; SIGTERM stops it cleanly and it resumes."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from render_helpers import SCENE_49, SMALL

from simulator.campaign import verify_campaign
from simulator.campaign.lease import LOCK_NAME, hold_folder
from simulator.campaign.manifest import file_sha256
from simulator.cli import main


def _set(items: list[str]) -> list[str]:
    return [arg for item in items for arg in ("--set", item)]


def _render(out: Path, *extra: str) -> list[str]:
    return ["render", str(SCENE_49), "--out", str(out), "--quiet", *_set(SMALL), *extra]


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def test_locked_folder_is_one_line_and_exit_2(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    with hold_folder(out):
        assert main(_render(out, "--frames", "1")) == 2
    err = _error_line(capsys)
    assert "another run" in err and f"PID {os.getpid()}" in err
    assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME]


def test_frame_too_large_for_memory_is_refused_before_allocating(tmp_path, capsys):
    out = tmp_path / "run"
    start = time.perf_counter()
    assert main(_render(out, "--frames", "1", "--workers", "2", "--set", "detector.width_px=65536",
                        "--set", "detector.height_px=65536")) == 2
    assert time.perf_counter() - start < 30
    err = _error_line(capsys)
    assert "65536 x 65536" in err and "GiB" in err and "MemAvailable" in err and "2 rendering processes" in err
    assert not out.exists()


def test_foreign_file_and_conflicting_options_are_one_line(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "frame_000000.exr").write_text("a user's file\n")
    assert main(_render(out, "--frames", "1")) == 2
    assert "frame_000000.exr" in _error_line(capsys)
    assert (out / "frame_000000.exr").read_text() == "a user's file\n"
    assert main(_render(tmp_path / "other", "--frames", "1", "--workers", "2", "--dask-workers", "2")) == 2
    assert "--workers=2" in _error_line(capsys)
    assert main(_render(tmp_path / "other", "--frames", "1", "--dask-workers", "0")) == 2
    assert "--dask-workers=0" in _error_line(capsys)
    assert not (tmp_path / "other").exists()


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigterm_records_frames_in_flight_and_the_same_command_resumes(tmp_path):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "campaign"))
    from campaign_helpers import descendants, session_members

    out, reference = tmp_path / "run", tmp_path / "reference"
    argv = _render(out, "--frames", "6", "--workers", "2")
    driver = subprocess.Popen([sys.executable, "-m", "simulator.cli", *argv], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while len(descendants(driver.pid)) < 2:  # the pool is up (its workers are still starting)
            assert driver.poll() is None, driver.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.02)
        driver.send_signal(signal.SIGTERM)
        _, err = driver.communicate(timeout=120)
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
            driver.wait()
    assert driver.returncode == 128 + signal.SIGTERM, err.decode()
    assert "SIGTERM" in err.decode() and "resumes" in err.decode()
    time.sleep(0.5)
    assert session_members(driver.pid) == set()
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "interrupted" and manifest["n_done"] < 6
    assert main(argv[:-2]) == 0  # the same command (serial this time) finishes the campaign
    assert main(_render(reference, "--frames", "6")) == 0
    assert verify_campaign(out) == {}
    assert {p.name: file_sha256(p) for p in out.glob("frame_*.exr")} == \
        {p.name: file_sha256(p) for p in reference.glob("frame_*.exr")}
    assert len(list(reference.glob("frame_*.exr"))) == 6
