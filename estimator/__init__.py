"""Spot-position estimators behind one interface.

``estimator.get(name, **options)`` returns an estimator; calling it as ``est(windows, priors=None,
origins=None)`` gives ``(B, 2)`` float64 positions ``(x, y)`` in frame pixels (x = column, y = row), and
``est.estimate(...)`` gives an :class:`Estimate` with uncertainties and per-spot :class:`Flag` bits.
``estimator.names()`` lists the registered names; ``estimator.build(name, forward_model, **options)`` builds
one for the :class:`simulator.optics.ForwardModel` that made the windows, from what the class declares it
uses (``Estimator.needs``: :data:`PRIORS`, :data:`AZIMUTH`, :data:`OPTICS`, :data:`NOISE`; see
:mod:`estimator.base`); ``estimator.crlb`` is the Cramer-Rao bound of
:mod:`estimator.bound`. Importing this package loads numpy only; estimator modules (and their
dependencies) are imported on the first ``get`` / ``names``, the bound on first access of ``crlb``.
"""
from typing import Any

from estimator.base import (
    AZIMUTH,
    NEEDS,
    NOISE,
    OPTICS,
    PRIORS,
    Estimate,
    Estimator,
    Flag,
    build,
    get,
    names,
    needs_of,
    register,
)

__all__ = ["AZIMUTH", "Estimate", "Estimator", "Flag", "NEEDS", "NOISE", "OPTICS", "PRIORS", "build", "crlb", "get",
           "names", "needs_of", "register"]


def __getattr__(name: str) -> Any:
    if name == "crlb":
        from estimator.bound import crlb

        return crlb
    raise AttributeError(f"module 'estimator' has no attribute {name!r}")
