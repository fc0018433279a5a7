"""The trained networks behind the estimator interface.

- ``net``: the robust design (``NetConfig(design="robust")``, :mod:`estimator.net.inputs`): position =
  robust start + predicted offset - the tilt's shift, conditioned on the window-frame aberration at any
  field azimuth and on the window's signal and noise levels, with a per-axis ``sigma_xy``; inputs outside
  the training range are flagged ``OUT_OF_RANGE``.
- ``net-paper``: the paper's network (eq. 6): position = CoG - predicted bias, where the CoG is the plain
  centre of gravity of the whole window (the one the data set's ``bias_xy = cog_xy - truth_xy`` labels
  were computed with, :func:`estimator.classic.weighted_centroid` of the raw pixels) and the bias is the
  network's prediction from the window and five Seidel numbers; no uncertainty; azimuths within 0.02 rad
  of a multiple of pi only.
- ``net-notoken``: the ablation trained without the condition token (the prior is validated and ignored).

Positions are float64 except the network itself, which runs in float32
(:class:`estimator.net.predict.NetPredictor`): its output is a correction of a few px at most, so float32
rounding contributes ~1e-7 px (``precision="bfloat16"`` trades more for speed: docs/network.md). The
paper's networks return the window centre for ``NO_SIGNAL`` windows (no positive weight for the CoG);
``net`` flags a window whose start finds no pixel above its threshold ``NO_SIGNAL`` and still locates the
spot (:func:`estimator.net.predict.robust_positions`), and returns the centre only for a constant window.

torch is imported when an estimator is constructed, not when this module is imported.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from estimator.base import AZIMUTH, PRIORS, Estimate, Estimator, Flag, register, window_centre, window_frame_seidel
from estimator.classic import weighted_centroid
from simulator import validate
from simulator.optics.pupil import WINDOW_FRAME_ATOL_RAD

__all__ = ["CHECKPOINT_DIR", "DEFAULT_CHECKPOINTS", "NetEstimator", "NoTokenNetEstimator", "PaperNetEstimator"]

CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"
"""Folder of the shipped checkpoints."""

DEFAULT_CHECKPOINTS: dict[str, Path] = {
    "net": CHECKPOINT_DIR / "net.pt",
    "net-paper": CHECKPOINT_DIR / "net-paper.pt",
    "net-notoken": CHECKPOINT_DIR / "net-notoken.pt",
}


@register("net")
@dataclasses.dataclass(frozen=True)
class NetEstimator(Estimator):
    """Aberration-conditioned CNN-Transformer, robust design (module notes): ``start + offset - tilt``
    with a per-axis ``sigma_xy``, at any field azimuth.

    Parameters
    ----------
    checkpoint : str or Path
        A checkpoint written by ``doublespot train`` (``best.pt``); default
        ``estimator/net/checkpoints/net.pt``.
    device : str
        ``"cpu"`` or ``"cuda[:k]"``.
    batch_size : int
        Windows per forward pass, >= 1.
    precision : {"float32", "bfloat16"}
        Arithmetic of the forward pass (:class:`estimator.net.predict.NetPredictor`): ``"float32"``
        (default), or ``"bfloat16"`` for speed where the device computes it natively (docs/network.md
        measures both; positions, sigma and flags are still formed in float64).
    sigma_calibration : str or Path
        ``"auto"`` (default): a robust network's ``sigma_xy`` is multiplied by the factors of
        ``<checkpoint stem>.sigma-calibration.json`` next to the checkpoint when that file exists
        (:mod:`estimator.net.calibration`; checked against the checkpoint's SHA-256); ``"off"``: the
        network's own sigma; a path: that calibration file (it must exist and match).

    Notes
    -----
    Windows must be 32 x 32 photo-electrons (the data set's); ``priors=None`` means a zero prior (the
    paper's uninformed ablation). ``NO_SIGNAL`` windows of the paper's design return the window centre; ``net``
    keeps its position and sigma there unless the window is constant (centre, infinite sigma).

    Raises
    ------
    FileNotFoundError
        At construction, when the checkpoint does not exist (the message names the path and the
        ``doublespot train`` command that makes it).
    ValueError
        When the checkpoint's network was trained with (or without) the condition token contrary to the
        estimator's name.
    """

    needs: ClassVar[frozenset[str]] = frozenset({PRIORS, AZIMUTH})  # its own optics: the checkpoint's

    checkpoint: str | Path = DEFAULT_CHECKPOINTS["net"]
    device: str = "cpu"
    batch_size: int = 1024
    sigma_calibration: str | Path = "auto"
    precision: str = "float32"

    conditioned: ClassVar[bool] = True
    design: ClassVar[str | None] = "robust"
    train_flags: ClassVar[str] = " --design robust --no-dropout"

    def __post_init__(self) -> None:
        path = Path(self.checkpoint)
        if not path.exists():  # a folder or a bad file is named by load_checkpoint
            raise FileNotFoundError(
                f"checkpoint: {str(path)!r} does not exist. Train the network with "
                f"`doublespot train --data DATA --out runs/{self.name}{self.train_flags}` "
                f"and copy runs/{self.name}/best.pt to {path} (or pass checkpoint=...); docs/network.md."
            )
        from estimator.net.predict import NetPredictor

        predictor = NetPredictor(path, device=self.device, batch_size=self.batch_size, precision=self.precision)
        if bool(predictor.condition) != self.conditioned:
            other = "net" if predictor.condition else "net-notoken"
            raise validate.fail(
                "checkpoint", f"a network trained {'with' if self.conditioned else 'without'} the condition token (this "
                f"one was trained {'with' if predictor.condition else 'without'} it; use {other!r})", str(path))
        if self.design is not None and predictor.design != self.design:
            other = "net" if predictor.design == "robust" else "net-paper"
            raise validate.fail("checkpoint", f"a {self.design!r} network (this one is {predictor.design!r}; use {other!r})",
                                str(path))
        object.__setattr__(self, "_predictor", predictor)
        object.__setattr__(self, "_calibration", self._load_calibration(path, predictor.design))

    def _load_calibration(self, checkpoint: Path, design: str | None) -> Any:
        from estimator.net.calibration import calibration_path, load_calibration

        choice = self.sigma_calibration
        if not isinstance(choice, (str, Path)):
            raise validate.fail("sigma_calibration", "'auto', 'off' or the path of a calibration file", choice)
        if choice == "off":
            return None
        if choice == "auto":
            path = calibration_path(checkpoint)
            if design != "robust" or not path.exists():
                return None
        elif design != "robust":
            raise validate.fail("sigma_calibration", "'auto' or 'off' for a network without a sigma head", str(choice))
        else:
            path = Path(choice)
        return load_calibration(path, checkpoint)

    @property
    def calibration(self) -> Any:
        """The :class:`estimator.net.calibration.SigmaCalibration` applied to ``sigma_xy``, or ``None``."""
        return self._calibration

    @property
    def predictor(self) -> Any:
        """The :class:`estimator.net.predict.NetPredictor` in use."""
        return self._predictor

    #: Largest distance (rad) of a prior's azimuth from a multiple of pi that is snapped onto it
    #: (:data:`simulator.optics.pupil.WINDOW_FRAME_ATOL_RAD`).
    azimuth_atol_rad: ClassVar[float] = WINDOW_FRAME_ATOL_RAD

    def _estimate_local_at_azimuth(self, windows: np.ndarray, priors: np.ndarray | None,
                                   azimuth_rad: np.ndarray | None) -> Estimate:
        """A robust network takes the priors at their azimuth (any angle). A paper network is conditioned
        in the window's axes: rotated priors are expressed there first (exact at azimuths 0 and pi; any
        other azimuth raises a ValueError naming ``azimuth_rad``)."""
        prior = np.zeros((windows.shape[0], 5)) if priors is None else priors
        if self._predictor.design == "robust":
            xy, sigma, flags = self._predictor.predict(windows, prior, azimuth_rad)
            if self._calibration is not None:
                sigma = self._calibration.apply(windows, sigma)
            return Estimate(xy, sigma, flags)
        if priors is not None and azimuth_rad is not None:
            priors = window_frame_seidel(priors, azimuth_rad, atol=self.azimuth_atol_rad)
        return self._estimate_local(windows, priors)

    def _estimate_local(self, windows: np.ndarray, priors: np.ndarray | None) -> Estimate:
        prior = np.zeros((windows.shape[0], 5)) if priors is None else priors
        if self._predictor.design == "robust":
            return self._estimate_local_at_azimuth(windows, prior, np.zeros(windows.shape[0]))
        cog_xy, flags = weighted_centroid(windows)
        bias = self._predictor.predict_bias(windows, prior)
        xy = cog_xy - bias
        none = (flags & np.uint8(Flag.NO_SIGNAL)) != 0
        xy[none] = window_centre(windows.shape)
        return Estimate(xy, None, flags)


@register("net-paper")
@dataclasses.dataclass(frozen=True)
class PaperNetEstimator(NetEstimator):
    """The paper's network (eq. 6): ``CoG - bias(window, five Seidel numbers)``, no uncertainty, azimuths
    within ``azimuth_atol_rad`` of a multiple of pi. Default checkpoint
    ``estimator/net/checkpoints/net-paper.pt``."""

    checkpoint: str | Path = DEFAULT_CHECKPOINTS["net-paper"]

    design: ClassVar[str | None] = "paper"
    train_flags: ClassVar[str] = ""


@register("net-notoken")
@dataclasses.dataclass(frozen=True)
class NoTokenNetEstimator(NetEstimator):
    """A network trained without the condition token (ablation). Of the robust design (``doublespot train
    --design robust --no-condition``): ``start + offset(window, levels, start) - tilt``, the tilt's exact
    shift taken from the prior's S5 as ``net`` does (the shift is not the token) and the other four terms
    ignored. Of the paper's design: ``CoG - bias(window)``, the priors validated and ignored. Default
    checkpoint ``estimator/net/checkpoints/net-notoken.pt``."""

    needs: ClassVar[frozenset[str]] = frozenset({PRIORS, AZIMUTH})  # the robust design's tilt shift

    checkpoint: str | Path = DEFAULT_CHECKPOINTS["net-notoken"]

    conditioned: ClassVar[bool] = False
    design: ClassVar[str | None] = None
    train_flags: ClassVar[str] = " --no-condition"

    def _estimate_local_at_azimuth(self, windows: np.ndarray, priors: np.ndarray | None,
                                   azimuth_rad: np.ndarray | None) -> Estimate:
        """The paper design's ablation ignores the prior, so it takes spots at any azimuth; the robust one
        takes the prior's tilt at its azimuth (:meth:`NetEstimator._estimate_local_at_azimuth`)."""
        if self._predictor.design != "robust":
            priors = None
        return super()._estimate_local_at_azimuth(windows, priors, azimuth_rad)
