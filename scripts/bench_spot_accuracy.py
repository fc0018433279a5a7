"""Accuracy versus time of the spot model: sweep pupil samples N, sub-pixel nodes q, rule and precision.

Writes ``spot-accuracy-vs-time.{json,md,png}`` (default into ``docs/benchmarks``); the logic lives in
:mod:`benchmarks.spot`.

Usage::

    python scripts/bench_spot_accuracy.py [--quick] [--out docs/benchmarks]
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.spot import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
