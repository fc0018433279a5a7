"""The render-speed report lists the measured whole sequences (``bench_render.py --full-sequences``)."""
from __future__ import annotations

from benchmarks.render import SEQUENCE_SCENES, main, markdown_report


def _result(sequences):
    steps = {"median_ms": 1.0, "mean_ms": 1.0, "min_ms": 1.0}
    machine = {"cpu": "cpu", "logical_cores": 2, "usable_cores": 2, "load_average_1_5_15": [0.1, 0.2, 0.3]}
    return {"scene": "scenes/wedge-49px.toml", "overrides": [], "machine_before": machine,
            "machine_after": machine, "campaigns": [],
            "frame": {"frames": 1, "first_frame_s": 1.0, "compression": "PIZ", "steps": {"detector": steps},
                      "total": steps}, **({"sequences": sequences} if sequences else {})}


def test_report_has_the_measured_sequences_and_marks_partial_ones():
    assert SEQUENCE_SCENES == ("scenes/wedge-49px.toml", "scenes/wedge-115px.toml")
    sequence = {"scene": "scenes/wedge-49px.toml", "frames": 1738, "sequence_frames": 1738, "full_sequence": True,
                "workers": 2, "wall_s": 1200.0, "frames_per_s": 1.45, "worker_cpu_s": 2100.0,
                "load_before_1_5_15": [0.1, 0.1, 0.1],
                "load_during_1min": {"mean": 2.0, "max": 2.1, "samples": 120}, "load_after_1_5_15": [2.0, 1.9, 1.2]}
    partial = dict(sequence, scene="scenes/wedge-115px.toml", frames=4, sequence_frames=1797, full_sequence=False)
    text = markdown_report(_result([sequence, partial]))
    assert "## Whole sequences, measured end to end" in text
    assert "| `scenes/wedge-49px.toml` | 1738 | 2 | 20.00 | 1.45 | 1.21 |" in text
    assert "4 of 1797 (partial)" in text
    assert "Whole sequences" not in markdown_report(_result(None))


def test_bad_full_options_are_refused(capsys):
    for argv in (["--full-sequences", "--full-frames", "0"], ["--full-workers", "0"]):
        try:
            main(argv)
        except SystemExit as stop:
            assert stop.code == 2
        else:
            raise AssertionError(f"{argv} was accepted")
    assert "--full-frames=0" in capsys.readouterr().err
