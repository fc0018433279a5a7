"""Classic estimators: CPU and wall time per spot of cog, tcog, atcog, iwcog, windowed and gfit on noisy
32 x 32 Gaussian windows, and the GFit fallback rate versus photons, with the machine it ran on.

Writes ``classic-estimators.{json,md}`` (default into ``docs/benchmarks``); the logic lives in
:mod:`benchmarks.classic`. numpy runs with one BLAS thread unless ``OPENBLAS_NUM_THREADS`` /
``OMP_NUM_THREADS`` are set.

Usage::

    python scripts/bench_classic.py [--timing-spots 2000] [--fallback-spots 1000]
                                    [--photons 100 300 1000 10000 100000] [--repeats 3] [--seed 0]
                                    [--out docs/benchmarks]
"""
import os
import sys
from pathlib import Path

# Before numpy is imported: the thread count of its BLAS is fixed at load time.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.classic import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
