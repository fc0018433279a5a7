"""OpenEXR frames: lossless pixels (checked with a second reader), exact truth, atomic writes."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from simulator.io import FrameFormatError, read_frame, read_truth, remove_partials, write_frame
from simulator.io.atomic import is_partial_name

TRICKY_FLOATS = [1000.37, 0.1 + 0.2, 1.0 / 3.0, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308,
                 -0.0, 123456789.12345679, np.float64(np.pi), np.nextafter(1.0, 2.0)]


def _truth(**extra):
    return {
        "scene_hash": "0123abcd", "seed": 7, "frame_index": 42,
        "spots": [
            {"path": "front", "position_px": [1023.4999999999999, 987.1234567890123],
             "seidel_rad": [0.1, -0.2, 1e-17, 3.0, np.float64(-0.5)], "power": 0.034},
            {"path": "rear", "position_px": np.array([1072.502, 987.1234567890124]),
             "seidel_rad": np.zeros(5), "power": np.float64(0.0323)},
        ],
        **extra,
    }


def _noisy_frame(shape, seed=0):
    rng = np.random.default_rng(seed)
    image = (rng.poisson(100.0, shape) + rng.normal(0.0, 3.0, shape)).astype(np.float32)
    return image


def _partials(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if is_partial_name(p.name)]


def test_pixels_bit_identical_and_float64_truth_exact(tmp_path):
    image = _noisy_frame((48, 64))
    image[0, :4] = [np.float32(1.4e-45), -0.0, np.finfo(np.float32).max, np.float32(16777217.0)]
    truth = _truth(extra_values=TRICKY_FLOATS)
    write_frame(tmp_path / "f.exr", image, truth, compression="PIZ")
    back, back_truth = read_frame(tmp_path / "f.exr")
    assert back.dtype == np.float32 and back.shape == (48, 64)
    assert np.array_equal(back.view(np.uint32), image.view(np.uint32))
    for written, read in zip(TRICKY_FLOATS, back_truth["extra_values"], strict=True):
        assert np.float64(written).tobytes() == np.float64(read).tobytes()
    assert back_truth["spots"][0]["position_px"] == [1023.4999999999999, 987.1234567890123]
    assert back_truth["spots"][1]["position_px"] == [1072.502, 987.1234567890124]
    assert back_truth["spots"][1]["power"] == 0.0323
    assert back_truth["frame_index"] == 42 and back_truth["software_version"]
    assert read_truth(tmp_path / "f.exr") == back_truth


@pytest.mark.parametrize("compression", ["ZIP", "PIZ"])
def test_full_frame_matches_mitsuba_bitmap_bit_for_bit(tmp_path, compression):
    from simulator.backend import mitsuba_variant

    mi = mitsuba_variant("scalar_rgb")
    image = _noisy_frame((2048, 2048), seed=1)
    path = tmp_path / f"frame_{compression}.exr"
    sha = write_frame(path, image, _truth(), compression=compression)
    ours, _ = read_frame(path)
    theirs = np.array(mi.Bitmap(str(path)), copy=True).reshape(2048, 2048)
    assert theirs.dtype == np.float32
    assert np.array_equal(ours.view(np.uint32), image.view(np.uint32))
    assert np.array_equal(theirs.view(np.uint32), image.view(np.uint32))
    assert len(sha) == 64 and path.stat().st_size > 0


@pytest.mark.parametrize("compression", ["DWAA", "DWAB", "dwaa_compression", "PXR24", "B44", "B44A"])
def test_lossy_compression_refused(tmp_path, compression):
    with pytest.raises(ValueError, match="lossy"):
        write_frame(tmp_path / "f.exr", _noisy_frame((8, 8)), _truth(), compression=compression)
    assert list(tmp_path.iterdir()) == []


def test_unknown_compression_lists_allowed(tmp_path):
    with pytest.raises(ValueError, match="allowed.*ZIP.*PIZ"):
        write_frame(tmp_path / "f.exr", _noisy_frame((8, 8)), _truth(), compression="JPEG")


@pytest.mark.parametrize("image, match", [
    (np.zeros((4, 4, 3), np.float32), "2-D"),
    (np.array([[1.0, np.nan]]), "non-finite"),
    (np.array([[1.0, 1e39]]), "non-finite"),
    (np.zeros((2, 2), complex), "real"),
])
def test_bad_image_refused(tmp_path, image, match):
    with pytest.raises(ValueError, match=match):
        write_frame(tmp_path / "f.exr", image, _truth())


@pytest.mark.parametrize("change, match", [
    ({"spots": None}, "spots"),
    ({"seed": -1}, "seed"),
    ({"nan_field": float("nan")}, "finite"),
    ({"spots": [{"path": "front", "position_px": [1.0], "seidel_rad": [0.0] * 5, "power": 1.0}]},
     "position_px"),
    ({"spots": [{"path": "front", "position_px": [1.0, 2.0], "seidel_rad": [0.0] * 5}]}, "power"),
])
def test_bad_truth_refused(tmp_path, change, match):
    truth = _truth()
    truth.update(change)
    truth = {k: v for k, v in truth.items() if v is not None}
    with pytest.raises(ValueError, match=match):
        write_frame(tmp_path / "f.exr", _noisy_frame((8, 8)), truth)


def test_crash_mid_write_never_leaves_partial_under_final_name(tmp_path, monkeypatch):
    path = tmp_path / "frame.exr"
    old = _noisy_frame((16, 16), seed=1)
    write_frame(path, old, _truth())
    old_bytes = path.read_bytes()

    def crash(fd):
        raise OSError("simulated power cut during fsync")

    monkeypatch.setattr(os, "fsync", crash)
    with pytest.raises(OSError, match="simulated"):
        write_frame(path, _noisy_frame((16, 16), seed=2), _truth())
    with pytest.raises(OSError, match="simulated"):
        write_frame(tmp_path / "new.exr", _noisy_frame((16, 16), seed=2), _truth())
    monkeypatch.undo()
    assert path.read_bytes() == old_bytes
    assert not (tmp_path / "new.exr").exists()
    assert _partials(tmp_path) == []


def test_killed_process_leaves_only_a_recognisable_partial(tmp_path):
    """A process killed between writing and renaming leaves the final name absent and a partial file."""
    script = textwrap.dedent(f"""
        import os, numpy as np
        from simulator.io import write_frame
        os.replace = lambda *a: os._exit(3)
        write_frame({str(tmp_path / "frame.exr")!r}, np.ones((32, 32), np.float32),
                    {{"scene_hash": "h", "seed": 1, "frame_index": 0, "spots": []}})
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=60)
    assert result.returncode == 3, result.stderr.decode()
    assert not (tmp_path / "frame.exr").exists()
    assert len(_partials(tmp_path)) == 1
    assert remove_partials(tmp_path) == ["frame.exr"]
    assert list(tmp_path.iterdir()) == []


def test_truncated_or_foreign_file_raises_frame_format_error(tmp_path):
    path = tmp_path / "f.exr"
    write_frame(path, _noisy_frame((64, 64)), _truth())
    data = path.read_bytes()
    (tmp_path / "cut.exr").write_bytes(data[: len(data) // 2])
    (tmp_path / "junk.exr").write_bytes(b"not an exr file")
    with pytest.raises(FrameFormatError):
        read_frame(tmp_path / "cut.exr")
    with pytest.raises(FrameFormatError):
        read_frame(tmp_path / "junk.exr")
    with pytest.raises(FileNotFoundError):
        read_frame(tmp_path / "absent.exr")
    with pytest.raises(FrameFormatError, match="no channel"):
        read_frame(path, channel="R")
