"""The aberration-conditioned CNN-Transformer (paper Sections 2.3-2.4): model, size, data, training,
checkpoints and inference.

The names below load on first use (PEP 562), so importing a submodule such as the CLI stays free of
torch until a command needs it.
"""
from __future__ import annotations

import importlib

from estimator.net import estimator as _estimators  # noqa: F401  (registers "net", "net-notoken")

_EXPORTS = {
    "AberrationConditionedNet": "estimator.net.model",
    "NetConfig": "estimator.net.model",
    "Normalisation": "estimator.net.model",
    "NetPredictor": "estimator.net.predict",
    "ModelSize": "estimator.net.size",
    "count_flops": "estimator.net.size",
    "count_parameters": "estimator.net.size",
    "model_size": "estimator.net.size",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'estimator.net' has no attribute {name!r}")
