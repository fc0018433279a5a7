"""``doublespot render`` and ``doublespot preview`` called as ``main([...])``."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from render_helpers import SCENE_49, SMALL

from simulator.campaign import verify_campaign
from simulator.cli import main
from simulator.io import read_frame
from simulator.render import FrameRenderer
from simulator.scene import load_scene


def _set(items: list[str]) -> list[str]:
    return [arg for item in items for arg in ("--set", item)]


def test_render_writes_a_campaign_with_a_manifest(tmp_path: Path) -> None:
    out = tmp_path / "run"
    overrides = SMALL + ["ghosts.max_order=2"]
    argv = ["render", str(SCENE_49), "--frames", "2", "--start", "3", "--out", str(out), "--quiet",
            *_set(overrides)]
    assert main(argv) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    scene = load_scene(SCENE_49, overrides)
    assert sorted(manifest["frames"]) == ["frame_000003.exr", "frame_000004.exr"]
    assert json.dumps(manifest).count(scene.scene_hash) >= 1
    assert verify_campaign(out) == {}
    image, truth = read_frame(out / "frame_000004.exr")
    direct, _ = FrameRenderer(scene)(4)
    assert np.array_equal(image, direct)
    assert truth["frame_index"] == 4 and [s["path"] for s in truth["spots"]] == ["front", "rear", "ghost2"]
    # A rerun finds everything complete and renders nothing.
    before = {p.name: p.stat().st_mtime_ns for p in out.glob("frame_*.exr")}
    assert main(argv) == 0
    assert before == {p.name: p.stat().st_mtime_ns for p in out.glob("frame_*.exr")}


def test_bad_override_gives_a_clear_error(tmp_path: Path, capsys) -> None:
    assert main(["render", str(SCENE_49), "--frames", "1", "--out", str(tmp_path / "x"),
                 "--set", "laser.incidence_deg=95"]) == 2
    err = capsys.readouterr().err
    assert "laser.incidence_deg" in err and "95" in err and "[0.0, 80.0]" in err
    assert main(["render", str(SCENE_49), "--frames", "1", "--out", str(tmp_path / "x"), "--set", "nonsense"]) == 2
    assert "dotted.key=value" in capsys.readouterr().err
    assert main(["render", str(SCENE_49), "--frames", "0", "--out", str(tmp_path / "x")]) == 2
    assert "--frames=0" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_preview_marks_the_spots(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert main(["render", str(SCENE_49), "--frames", "1", "--out", str(out), "--quiet", *_set(SMALL)]) == 0
    png = tmp_path / "frame.png"
    assert main(["preview", str(out / "frame_000000.exr"), "--out", str(png)]) == 0
    from matplotlib.image import imread

    pixels = imread(png)
    assert pixels.ndim == 3 and pixels.shape[0] >= 400 and pixels.shape[1] >= 600
    # The cyan truth markers are drawn (pure cyan does not occur in the magma colour map).
    cyan = (pixels[..., 0] < 0.1) & (pixels[..., 1] > 0.9) & (pixels[..., 2] > 0.9)
    assert cyan.sum() > 50
    assert main(["preview", str(tmp_path / "missing.exr"), "--out", str(png)]) == 2
