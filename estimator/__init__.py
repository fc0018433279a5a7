"""Spot-position estimators behind one interface.

``estimator.get(name, **options)`` returns an estimator; calling it as ``est(windows, priors=None,
origins=None)`` gives ``(B, 2)`` float64 positions ``(x, y)`` in frame pixels (x = column, y = row), and
``est.estimate(...)`` gives an :class:`Estimate` with uncertainties and per-spot :class:`Flag` bits.
``estimator.names()`` lists the registered names. Importing this package loads numpy only; estimator
modules (and their dependencies) are imported on the first ``get`` / ``names``.
"""
from estimator.base import Estimate, Estimator, Flag, get, names, register

__all__ = ["Estimate", "Estimator", "Flag", "get", "names", "register"]
