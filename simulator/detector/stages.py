"""Typed, frozen detector-noise stages and the pipeline that applies the declared ones in a fixed order.

A stage that is not declared (``None``) is off: it costs nothing and changes no pixel. The order is fixed
here, once, and never chosen by a scene::

    background -> shot -> full_well -> read -> gain -> adc

Each stage is a frozen dataclass validated on construction, with one interface:
``stage(values, rng) -> values`` for the simulation and ``stage.moments(mean, var) -> (mean, var)`` for
the closed-form first two moments of the output, which the likelihood and the Cramer-Rao bound use.
Values are in e- up to and including ``read`` and in ADU after ``gain``; without a gain stage the
output stays in e- (gain 1).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from .. import validate
from . import noise


@dataclass(frozen=True)
class Background:
    """Uniform expected background added to the expected image before shot noise.

    Attributes
    ----------
    level_e : float
        Expected background photo-electrons per pixel (stray light, dark charge), in [0, 1e15].
    """

    level_e: float

    name: ClassVar[str] = "background"

    def __post_init__(self) -> None:
        level = validate.number("background.level_e", self.level_e, 0.0, noise.MAX_EXPECTED_E)
        object.__setattr__(self, "level_e", level)

    def __call__(self, values: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return values + self.level_e

    def moments(self, mean: np.ndarray, var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return mean + self.level_e, var


@dataclass(frozen=True)
class ShotNoise:
    """Poisson shot noise on the expected photo-electrons (signal + background). No parameters."""

    name: ClassVar[str] = "shot"

    def __call__(self, values: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return noise.shot_noise(values, rng)

    def moments(self, mean: np.ndarray, var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # A Poisson count of a random rate: Var = E[rate] + Var[rate].
        return mean, var + mean


@dataclass(frozen=True)
class FullWell:
    """Charge saturation: the collected photo-electrons are clipped at the full-well capacity.

    Attributes
    ----------
    capacity_e : float
        Full-well capacity in e-, > 0. Applied to the charge, before read noise is added on readout.
    """

    capacity_e: float

    name: ClassVar[str] = "full_well"

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "capacity_e", validate.number("full_well.capacity_e", self.capacity_e, 0.0, low_open=True)
        )

    def __call__(self, values: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return noise.clip_full_well(values, self.capacity_e)

    def moments(self, mean: np.ndarray, var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # Clipping has no closed form; the moments hold only well below saturation.
        return mean, var


@dataclass(frozen=True)
class ReadNoise:
    """Zero-mean Gaussian read noise added to the charge.

    Attributes
    ----------
    sigma_e : float
        Standard deviation in e- rms, finite and >= 0.
    """

    sigma_e: float

    name: ClassVar[str] = "read"

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma_e", validate.number("read.sigma_e", self.sigma_e, 0.0))

    def __call__(self, values: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return noise.read_noise(values, self.sigma_e, rng)

    def moments(self, mean: np.ndarray, var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return mean, var + self.sigma_e**2


@dataclass(frozen=True)
class Gain:
    """Conversion from e- to ADU: ``adu = electrons / e_per_adu + offset_adu``.

    Attributes
    ----------
    e_per_adu : float
        Conversion gain in e- per ADU, finite and > 0.
    offset_adu : float
        Bias level in ADU, finite and >= 0.
    """

    e_per_adu: float
    offset_adu: float = 0.0

    name: ClassVar[str] = "gain"

    def __post_init__(self) -> None:
        object.__setattr__(self, "e_per_adu", validate.number("gain.e_per_adu", self.e_per_adu, 0.0, low_open=True))
        object.__setattr__(self, "offset_adu", validate.number("gain.offset_adu", self.offset_adu, 0.0))

    def __call__(self, values: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return noise.electrons_to_adu(values, self.e_per_adu, self.offset_adu)

    def moments(self, mean: np.ndarray, var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return mean / self.e_per_adu + self.offset_adu, var / self.e_per_adu**2


@dataclass(frozen=True)
class Adc:
    """ADC quantisation and saturation: round to the nearest code and clip to ``[0, 2**bits - 1]``.

    Attributes
    ----------
    bits : int
        Bit depth, an integer in [1, 24].
    """

    bits: int

    name: ClassVar[str] = "adc"

    def __post_init__(self) -> None:
        object.__setattr__(self, "bits", validate.integer("adc.bits", self.bits, 1, noise.MAX_ADC_BITS))

    def __call__(self, values: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return noise.quantise_adc(values, self.bits)

    def moments(self, mean: np.ndarray, var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # Sheppard's correction: rounding adds 1/12 ADU^2 when the input is smooth on the 1 ADU scale.
        return mean, var + 1.0 / 12.0


Stage = Background | ShotNoise | FullWell | ReadNoise | Gain | Adc

#: Stage name -> class, in the fixed order in which the pipeline applies them.
STAGE_TYPES: dict[str, type] = {cls.name: cls for cls in (Background, ShotNoise, FullWell, ReadNoise, Gain, Adc)}


@dataclass(frozen=True)
class DetectorNoise:
    """The detector-noise pipeline: only the declared stages, in the fixed order of ``STAGE_TYPES``.

    ``DetectorNoise()`` declares nothing and returns the expected image unchanged (as float64 or the
    requested dtype). The photo-electron data set uses
    ``DetectorNoise(shot=ShotNoise(), read=ReadNoise(sigma_e))`` on an expected image that already holds
    its background (see :func:`simulator.detector.noise.expected_electrons`).

    Attributes
    ----------
    background, shot, full_well, read, gain, adc
        The stages; ``None`` (default) is off.
    """

    background: Background | None = None
    shot: ShotNoise | None = None
    full_well: FullWell | None = None
    read: ReadNoise | None = None
    gain: Gain | None = None
    adc: Adc | None = None

    def __post_init__(self) -> None:
        for name, cls in STAGE_TYPES.items():
            validate.instance(name, getattr(self, name), cls, optional=True)

    @classmethod
    def from_tables(cls, tables: Mapping[str, Mapping[str, Any] | None]) -> "DetectorNoise":
        """Build the pipeline from parsed tables, e.g. ``{"shot": {}, "read": {"sigma_e": 3.0}}``.

        Keys are stage names, values the stage's fields. An unknown stage or field raises ``ValueError``
        listing the valid ones.
        """
        stages = {}
        for key, table in tables.items():
            if key not in STAGE_TYPES:
                raise ValueError(f"unknown detector-noise stage {key!r}; valid stages: {', '.join(STAGE_TYPES)}")
            stage_cls = STAGE_TYPES[key]
            table = dict(table or {})
            valid = [f.name for f in fields(stage_cls)]
            unknown = sorted(set(table) - set(valid))
            if unknown:
                raise ValueError(
                    f"unknown field(s) {', '.join(unknown)} in stage {key!r}; "
                    f"valid fields: {', '.join(valid) or 'none'}"
                )
            try:
                stages[key] = stage_cls(**table)
            except TypeError as error:
                raise ValueError(f"stage {key!r} needs the fields {', '.join(valid)}: {error}") from error
        return cls(**stages)

    @property
    def stages(self) -> tuple[Stage, ...]:
        """The declared stages, in the order they are applied."""
        return tuple(getattr(self, name) for name in STAGE_TYPES if getattr(self, name) is not None)

    @property
    def unit(self) -> str:
        """Unit of the output: ``"ADU"`` with a gain stage, otherwise ``"e-"``."""
        return "ADU" if self.gain is not None else "e-"

    def __call__(self, expected_e: ArrayLike, rng: np.random.Generator, *, dtype: Any = np.float64) -> np.ndarray:
        """Simulate one noisy realisation of the expected image.

        Parameters
        ----------
        expected_e : array_like, any shape
            Expected photo-electrons per pixel before the background stage, finite, in [0, 1e15];
            e.g. ``(B, H, W)`` windows or an ``(H, W)`` frame, indexed ``[..., row, col]``.
        rng : numpy.random.Generator
            Source of randomness. The draws happen stage by stage (all Poisson draws, then all Gaussian
            ones), each filling the array in C order: the same generator state gives the same bytes.
        dtype : float64 (default) or float32
            Output dtype. All computation is float64; float32 output is a final cast and safe: it holds
            every integer up to 2**24 (1.7e7) exactly, above any full well and every ADC code up to 24
            bits, and its relative rounding (6e-8) is far below the relative shot noise 1/sqrt(n) of any
            count n < 1e14.

        Returns
        -------
        numpy.ndarray, same shape
            Noisy pixel values in :attr:`unit`.
        """
        out_dtype = validate.float_dtype("dtype", dtype)
        values = validate.array("expected_e", expected_e, 0.0, noise.MAX_EXPECTED_E)
        validate.generator("rng", rng)
        for stage in self.stages:
            values = stage(values, rng)
        return values.astype(out_dtype, copy=False)

    def moments(self, expected_e: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Closed-form mean and variance of the output per pixel, given the expected image.

        Exact for shot noise, read noise, background and gain: mean ``lambda / g + offset`` and variance
        ``(lambda + sigma_r**2) / g**2`` with ``lambda = expected_e + level_e``. The ADC adds 1/12 ADU^2
        (Sheppard's correction), accurate when the input is smooth on the 1 ADU scale, e.g. read noise of
        at least about 0.5 ADU. Saturation (full well, ADC range) is ignored: the moments hold where the
        clipping levels are several standard deviations above the mean.

        Returns
        -------
        (mean, var) : float64 arrays of the input's shape, in :attr:`unit` and its square.
        """
        mean = validate.array("expected_e", expected_e, 0.0, noise.MAX_EXPECTED_E)
        var = np.zeros_like(mean)
        for stage in self.stages:
            mean, var = stage.moments(mean, var)
        return mean, var

    def variance(self, expected_e: ArrayLike) -> np.ndarray:
        """Closed-form variance of the output per pixel (see :meth:`moments`)."""
        return self.moments(expected_e)[1]
