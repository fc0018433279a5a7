"""The writers of :mod:`simulator.io.atomic`: content, mode, no temporary file left, the old file kept when
the writing fails."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

from simulator.io.atomic import (
    atomic_copy_file,
    atomic_write_json,
    atomic_write_npz,
    atomic_write_text,
    atomic_write_with,
    is_partial_name,
    save_figure,
)


def _only(folder, *names):
    assert sorted(p.name for p in folder.iterdir()) == sorted(names)


def test_text_json_npz_and_copy(tmp_path):
    text = atomic_write_text(tmp_path / "a.md", "caf\u00e9\n")
    assert text.read_bytes() == "caf\u00e9\n".encode()
    assert (text.stat().st_mode & 0o777) == 0o644
    js = atomic_write_json(tmp_path / "b.json", {"b": 1, "a": [1.5]}, sort_keys=True)
    assert js.read_text() == json.dumps({"a": [1.5], "b": 1}, indent=2) + "\n"
    with pytest.raises(ValueError):
        atomic_write_json(tmp_path / "b.json", {"x": float("nan")}, allow_nan=False)
    assert json.loads(js.read_text()) == {"a": [1.5], "b": 1}  # the refused write left the old file
    npz = atomic_write_npz(tmp_path / "c.npz", {"x": np.arange(3)}, compressed=True)
    with np.load(npz) as loaded:
        np.testing.assert_array_equal(loaded["x"], np.arange(3))
    copy = atomic_copy_file(text, tmp_path / "d.md")
    assert copy.read_bytes() == text.read_bytes()
    _only(tmp_path, "a.md", "b.json", "c.npz", "d.md")


def test_write_with_a_file_name_writer_and_its_failure(tmp_path):
    target = tmp_path / "mesh.ply"
    seen = []

    def writer(tmp):
        seen.append(tmp)
        tmp.write_bytes(b"ply\n")

    atomic_write_with(target, writer)
    assert target.read_bytes() == b"ply\n" and is_partial_name(seen[0].name) and seen[0].parent == tmp_path

    def broken(tmp):
        tmp.write_bytes(b"half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write_with(target, broken)
    assert target.read_bytes() == b"ply\n"
    _only(tmp_path, "mesh.ply")


def test_save_figure_takes_the_format_from_the_suffix(tmp_path):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(1, 1))
    fig.add_subplot().plot([0, 1], [1, 0])
    png = save_figure(fig, tmp_path / "f.png", dpi=50)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    svg = save_figure(fig, tmp_path / "f.svg")
    assert b"<svg" in svg.read_bytes()[:500]
    pdf = save_figure(fig, tmp_path / "f.bin", format="pdf")
    assert pdf.read_bytes()[:5] == b"%PDF-"
    _only(tmp_path, "f.png", "f.svg", "f.bin")
    assert not any(name.startswith(".") for name in os.listdir(tmp_path))
