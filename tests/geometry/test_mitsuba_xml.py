"""The wedge's Mitsuba scene: XML export parses back and traces identically; indices are explicit."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from simulator.geometry import WedgeTracer, scalar_mitsuba, trace, write_xml
from simulator.scene import load_scene

SCENES = Path(__file__).resolve().parents[2] / "scenes"


@pytest.mark.parametrize("name", ("wedge-49px", "wedge-115px"))
def test_xml_export_loads_in_mitsuba_and_traces_the_same(name: str, tmp_path: Path) -> None:
    scene = load_scene(SCENES / f"{name}.toml", {"laser.incidence_deg": 30.0, "ghosts.max_order": 2})
    path = write_xml(scene, tmp_path / f"{name}.xml")
    with scalar_mitsuba() as mi:
        loaded = mi.load_file(str(path), optimize=False)
        ids = sorted(s.id() for s in loaded.shapes())
        iors = {s.id(): str(s.bsdf()) for s in loaded.shapes()}
    assert ids == ["front", "rear", "receiver"]
    assert "1.45846" in iors["front"] and "1.45846" in iors["rear"]
    assert WedgeTracer(scene, mitsuba_scene=loaded)() == trace(scene)


def test_dielectric_states_the_ambient_index_explicitly(tmp_path: Path) -> None:
    """Mitsuba's default exterior would be air (1.000277); the scene's vacuum must reach the XML."""
    scene = load_scene(SCENES / "wedge-49px.toml")
    text = write_xml(scene, tmp_path / "w.xml").read_text()
    assert '<float name="ext_ior" value="1.0"' in text
    assert '<float name="int_ior" value="1.458464"' in text
    air = load_scene(SCENES / "wedge-49px.toml", ["ambient.type=air"])
    assert '<float name="ext_ior" value="1.000277"' in write_xml(air, tmp_path / "a.xml").read_text()


def test_shading_normal_is_exact_while_geometric_normal_is_not() -> None:
    """Why the tracer uses si.sh_frame.n: the rear normal's 36 urad tilt survives to 1e-7 relative."""
    scene = load_scene(SCENES / "wedge-49px.toml")
    tracer = WedgeTracer(scene)
    alpha = 35.84e-6
    with scalar_mitsuba() as mi:
        si = tracer._mitsuba_scene.ray_intersect(mi.Ray3f(mi.Point3f(1.0, 2.0, -5.0), mi.Vector3f(0, 0, -1)))
        shading = np.array(si.sh_frame.n, dtype=np.float64)
        geometric = np.array(si.n, dtype=np.float64)
    assert si.shape.id() == "rear"
    tilt = np.arctan2(np.hypot(shading[0], shading[1]), abs(shading[2]))
    assert tilt == pytest.approx(alpha, rel=1e-6)
    geometric_tilt = np.arctan2(np.hypot(geometric[0], geometric[1]), abs(geometric[2]))
    assert abs(geometric_tilt - alpha) > 1e-5 * alpha
