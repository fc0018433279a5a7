"""EXR frame cost: write and read time and file size of 2048 x 2048 frames (noisy float photo-electrons
and 12-bit ADC counts) with ZIP, PIZ and no compression, median of 5, and the machine it ran on.

Writes ``exr-io.{json,md}`` (default into ``docs/benchmarks``); the logic lives in
:mod:`benchmarks.exr_io`.

Usage::

    python scripts/bench_exr.py [--size 2048] [--repeats 5] [--compressions ZIP PIZ NONE] [--seed 0]
                                [--tmp DIR] [--out docs/benchmarks]
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.exr_io import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
