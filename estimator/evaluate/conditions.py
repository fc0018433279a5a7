"""The 18 named composite aberration conditions (paper Figure 3(3)) and their freshly rendered spots.

Each condition fixes the Seidel vector ``[S1 spherical, S2 coma, S3 astigmatism, S4 defocus, S5 tilt]``
(radians, the pupil normalisation of ``simulator.optics``). The spots of a condition are drawn exactly like
the data set's (:func:`simulator.dataset.make_samples`: truth uniform within ``translation_px`` of the
window centre, peak SNR uniform over ``snr_db_range``, shot and read noise from the per-sample generator
``SeedSequence([seed, index])``), except that every spot has the condition's Seidel vector instead of a
random one. The data set's own code renders them: :func:`render_condition` passes ``make_samples`` a spot
model that evaluates the condition's vector whatever vector it is given.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from simulator import validate

__all__ = ["AberrationCondition", "CONDITIONS", "dataset_config", "render_condition", "render_conditions"]

TWO_PI = 2.0 * math.pi
FOUR_PI = 4.0 * math.pi


@dataclasses.dataclass(frozen=True)
class AberrationCondition:
    """A named, fixed Seidel vector.

    Attributes
    ----------
    name : str
        Short label, e.g. ``"coma 4pi"``.
    seidel_rad : tuple of float
        ``(S1, S2, S3, S4, S5)`` in radians.
    """

    name: str
    seidel_rad: tuple[float, float, float, float, float]

    def __post_init__(self) -> None:
        s = validate.array("seidel_rad", self.seidel_rad)
        if s.shape != (5,):
            raise validate.fail("seidel_rad", "five finite numbers (S1..S5, rad)", self.seidel_rad)
        object.__setattr__(self, "seidel_rad", tuple(float(v) for v in s))


def _pure(term: str, k: int, strength: float, label: str) -> AberrationCondition:
    s = [0.0] * 5
    s[k] = strength
    return AberrationCondition(f"{term} {label}", tuple(s))


_TERMS = ("spherical", "coma", "astigmatism", "defocus", "tilt")
CONDITIONS: tuple[AberrationCondition, ...] = (
    *(_pure(t, k, v, lab) for k, t in enumerate(_TERMS) for v, lab in ((TWO_PI, "2pi"), (FOUR_PI, "4pi"))),
    AberrationCondition("coma + astigmatism 2pi", (0.0, TWO_PI, TWO_PI, 0.0, 0.0)),
    AberrationCondition("coma + astigmatism 4pi", (0.0, FOUR_PI, FOUR_PI, 0.0, 0.0)),
    AberrationCondition("coma - astigmatism 2pi", (0.0, TWO_PI, -TWO_PI, 0.0, 0.0)),
    AberrationCondition("coma + spherical 2pi", (TWO_PI, TWO_PI, 0.0, 0.0, 0.0)),
    AberrationCondition("astigmatism + defocus 2pi", (0.0, 0.0, TWO_PI, TWO_PI, 0.0)),
    AberrationCondition("coma + tilt 2pi", (0.0, TWO_PI, 0.0, 0.0, TWO_PI)),
    AberrationCondition("all five 2pi", (TWO_PI, TWO_PI, TWO_PI, TWO_PI, TWO_PI)),
    AberrationCondition("all five 2pi, alternating signs", (TWO_PI, -TWO_PI, TWO_PI, -TWO_PI, TWO_PI)),
)
"""Ten pure terms at 2 pi and 4 pi, then eight mixtures (2 pi per term unless named 4pi)."""


def dataset_config(config: dict) -> Any:
    """:class:`simulator.dataset.DatasetConfig` from a manifest's ``config`` dict (``DatasetConfig.to_dict``)."""
    from simulator.dataset import DatasetConfig

    return DatasetConfig.from_dict(config)


class _FixedSeidel:
    """A spot model that renders one fixed Seidel vector for every spot it is asked for."""

    def __init__(self, model: Any, seidel: np.ndarray) -> None:
        self._model, self._seidel = model, np.asarray(seidel, dtype=np.float64)

    def __call__(self, seidel: np.ndarray, centres: np.ndarray, azimuth_rad: Any = None) -> np.ndarray:
        fixed = np.broadcast_to(self._seidel, np.shape(seidel)).copy()
        return self._model(fixed, centres, azimuth_rad)


def render_condition(config: Any, condition: AberrationCondition, indices: np.ndarray,
                     model: Any = None) -> dict[str, np.ndarray]:
    """Noisy spots of one condition, in the data set's shard format (``make_samples``'s arrays).

    Parameters
    ----------
    config : simulator.dataset.DatasetConfig
        Optics, noise and draws of the data set; ``config.seed`` and ``indices`` choose the generators.
    condition : AberrationCondition
        The Seidel vector of every spot (also written to the ``seidel`` array).
    indices : numpy.ndarray
        Global sample indices ``(n,)``; sample ``i`` uses ``SeedSequence([config.seed, i])``.
    model : simulator.optics.SpotModel or None
        The data set's spot model (``None``: built from ``config``).

    Returns
    -------
    dict
        ``windows`` (n, W, W) float32 e-, ``truth_xy``, ``seidel``, ``snr_db``, ``signal_e``, ... as
        :func:`simulator.dataset.make_samples`.
    """
    from simulator.dataset import make_samples
    from simulator.dataset.generate import spot_model

    model = spot_model(config) if model is None else model
    seidel = np.asarray(condition.seidel_rad, dtype=np.float64)
    samples = make_samples(config, np.asarray(indices, dtype=np.int64), _FixedSeidel(model, seidel))
    samples["seidel"] = np.tile(seidel, (samples["windows"].shape[0], 1))
    return samples


def render_conditions(config: Any, n_per_condition: int, seed: int,
                      conditions: tuple[AberrationCondition, ...] = CONDITIONS) -> list[dict[str, np.ndarray]]:
    """:func:`render_condition` for each condition: ``n_per_condition`` spots with indices
    ``k * n_per_condition + [0, n)`` for condition ``k`` and the data set's configuration at seed ``seed``
    (so the spots are new draws, not those of the data set, and the same on every run)."""
    n_per_condition = validate.integer("n_per_condition", n_per_condition, 1)
    seed = validate.integer("seed", seed, 0)
    from simulator.dataset.generate import spot_model

    cfg = dataclasses.replace(config, seed=seed)
    model = spot_model(cfg)
    out = []
    for k, cond in enumerate(conditions):
        idx = k * n_per_condition + np.arange(n_per_condition)
        out.append(render_condition(cfg, cond, idx, model))
    return out
