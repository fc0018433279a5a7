"""Spacing invariance of the wedge double-spot bench (paper Sections 3.2 and 4).

- :mod:`estimator.spacing.simulated`: the simulated double-spot test (two spots a fixed distance apart,
  each with its own aberration, a common random displacement per frame, Poisson-Gaussian noise);
- :mod:`estimator.spacing.bench`: rendered campaigns end to end (read, detect, cut, calibration priors);
- :mod:`estimator.spacing.sequence`: every estimator on one sequence; :mod:`estimator.spacing.metrics`:
  spacing, SD, RMSE and the Cramer-Rao bound of the spacing; :mod:`estimator.spacing.roster`: which
  estimators run and how each gets its priors;
- :mod:`estimator.spacing.report`, :mod:`estimator.spacing.figures`, :mod:`estimator.spacing.cli`
  (``doublespot spacing``).

See ``docs/spacing.md``. Importing this package loads numpy only.
"""
from estimator.spacing.metrics import SpacingStats, along_axis, pair_spacing, spacing_bound, spacing_stats

__all__ = ["SpacingStats", "along_axis", "pair_spacing", "spacing_bound", "spacing_stats"]
