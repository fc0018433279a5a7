"""Render-speed benchmark: time per frame split into trace, spot windows, detector effects and EXR write,
frames per second of campaigns with 1 and 2 workers, and the paper sequence's extrapolated total time.

Writes ``render-speed.{json,md}`` (default into ``docs/benchmarks``); the logic lives in
:mod:`benchmarks.render`.

Usage::

    python scripts/bench_render.py [--frames 10] [--campaign-frames 12] [--scene scenes/wedge-49px.toml]
    python scripts/bench_render.py --full-sequences     # + both bench sequences end to end, 2 workers
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.render import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
