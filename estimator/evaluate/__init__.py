"""Evaluation of the estimators: accuracy against the truth and the Cramer-Rao bound, and what it costs
in time (``doublespot evaluate``, ``docs/evaluation.md``).

Modules: :mod:`~estimator.evaluate.metrics` (error statistics, SNR bins, the below-the-bound check, the
Pareto front), :mod:`~estimator.evaluate.conditions` (the 18 named aberration conditions),
:mod:`~estimator.evaluate.timing` (throughput and the machine), :mod:`~estimator.evaluate.runner` (the
evaluation of a split), :mod:`~estimator.evaluate.report` (JSON and Markdown),
:mod:`~estimator.evaluate.figures` (Pareto, KDE, CDF and per-SNR plots), :mod:`~estimator.evaluate.cli`.
Importing this package loads nothing beyond the standard library.
"""
