#!/usr/bin/env python
"""Model-corrected centroids (atcog-mc, windowed-mc, gfit-mc) against the Cramer-Rao bound: accuracy
against passes, estimated signal and background, perturbed priors, coverage of sigma_xy, speed with
per-spot priors and tabulated, and where the correction fails.

Writes ``docs/benchmarks/model-corrected.{json,md,png}`` (logic in :mod:`estimator.corrected_study`).
Usage::

    python scripts/bench_model_corrected.py                # 600 spots per regime (the full study)
    python scripts/bench_model_corrected.py --n 200        # a small run
    python scripts/bench_model_corrected.py --n 20 --diag-spots 5 --diag-draws 10 --frames 300 --out /tmp/mc
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from estimator.corrected_study import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
