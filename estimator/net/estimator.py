"""The trained network behind the estimator interface: ``net`` (conditioned on the Seidel prior) and
``net-notoken`` (the ablation trained without the condition token).

Rule (paper eq. 6): position = CoG - predicted bias, where the CoG is the plain centre of gravity of the
whole window (the one the data set's ``bias_xy = cog_xy - truth_xy`` labels were computed with,
:func:`estimator.classic.weighted_centroid` of the raw pixels) and the bias is the network's prediction
from the window and the prior. Both are float64 except the network itself, which runs in float32
(:class:`estimator.net.predict.NetPredictor`): its output is a correction of a few px at most, so float32
rounding contributes ~1e-7 px.

torch is imported when an estimator is constructed, not when this module is imported.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from estimator.base import Estimate, Estimator, register, window_frame_seidel
from estimator.classic import weighted_centroid

__all__ = ["CHECKPOINT_DIR", "DEFAULT_CHECKPOINTS", "NetEstimator", "NoTokenNetEstimator"]

CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"
"""Folder of the shipped checkpoints."""

DEFAULT_CHECKPOINTS: dict[str, Path] = {
    "net": CHECKPOINT_DIR / "net.pt",
    "net-notoken": CHECKPOINT_DIR / "net-notoken.pt",
}


@register("net")
@dataclasses.dataclass(frozen=True)
class NetEstimator(Estimator):
    """Aberration-conditioned CNN-Transformer: ``CoG - bias(window, prior)`` (module notes).

    Parameters
    ----------
    checkpoint : str or Path
        A checkpoint written by ``doublespot train`` (``best.pt``); default
        ``estimator/net/checkpoints/net.pt``.
    device : str
        ``"cpu"`` or ``"cuda[:k]"``.
    batch_size : int
        Windows per forward pass, >= 1.

    Notes
    -----
    Windows must be 32 x 32 photo-electrons (the data set's); ``priors=None`` means a zero prior (the
    paper's uninformed ablation). Positions carry no uncertainty; flags are those of the CoG
    (``NO_SIGNAL`` for a window without positive total).

    Raises
    ------
    FileNotFoundError
        At construction, when the checkpoint does not exist (the message names the path and the
        ``doublespot train`` command that makes it).
    ValueError
        When the checkpoint's network was trained with (or without) the condition token contrary to the
        estimator's name.
    """

    checkpoint: str | Path = DEFAULT_CHECKPOINTS["net"]
    device: str = "cpu"
    batch_size: int = 1024

    conditioned: ClassVar[bool] = True
    train_flags: ClassVar[str] = ""

    def __post_init__(self) -> None:
        path = Path(self.checkpoint)
        if not path.is_file():
            raise FileNotFoundError(
                f"checkpoint: {str(path)!r} does not exist. Train the network with "
                f"`doublespot train --data data/ds50k --out runs/{self.name}{self.train_flags}` "
                f"and copy runs/{self.name}/best.pt to {path} (or pass checkpoint=...)."
            )
        from estimator.net.predict import NetPredictor

        predictor = NetPredictor(path, device=self.device, batch_size=self.batch_size)
        if bool(predictor.condition) != self.conditioned:
            other = "net" if predictor.condition else "net-notoken"
            raise ValueError(
                f"checkpoint: {str(path)!r} holds a network trained "
                f"{'with' if predictor.condition else 'without'} the condition token; use {other!r}"
            )
        object.__setattr__(self, "_predictor", predictor)

    @property
    def predictor(self) -> Any:
        """The :class:`estimator.net.predict.NetPredictor` in use."""
        return self._predictor

    #: Largest distance (rad) of a prior's azimuth from a multiple of pi that is snapped onto it: a
    #: relative coefficient error of the same size (twice that for astigmatism, ``window_frame_seidel``).
    #: The bench's pointing jitter moves the spots' azimuth by up to ~1e-2 rad off pi; 0.02 rad keeps
    #: the snapping error at the level of a 1-2 % calibration.
    azimuth_atol_rad: ClassVar[float] = 0.02

    def _estimate_local_at_azimuth(self, windows: np.ndarray, priors: np.ndarray | None,
                                   azimuth_rad: np.ndarray | None) -> Estimate:
        """The network is conditioned in the window's axes: rotated priors are expressed there first
        (exact at azimuths 0 and pi; any other azimuth raises a ValueError naming ``azimuth_rad``)."""
        if priors is not None and azimuth_rad is not None:
            priors = window_frame_seidel(priors, azimuth_rad, atol=self.azimuth_atol_rad)
        return self._estimate_local(windows, priors)

    def _estimate_local(self, windows: np.ndarray, priors: np.ndarray | None) -> Estimate:
        cog_xy, flags = weighted_centroid(windows)
        prior = np.zeros((windows.shape[0], 5)) if priors is None else priors
        bias = self._predictor.predict_bias(windows, prior)
        return Estimate(cog_xy - bias, None, flags)


@register("net-notoken")
@dataclasses.dataclass(frozen=True)
class NoTokenNetEstimator(NetEstimator):
    """The same network trained without the condition token (ablation): ``CoG - bias(window)``; the
    priors are validated and ignored. Default checkpoint ``estimator/net/checkpoints/net-notoken.pt``."""

    checkpoint: str | Path = DEFAULT_CHECKPOINTS["net-notoken"]

    conditioned: ClassVar[bool] = False
    train_flags: ClassVar[str] = " --no-condition"
