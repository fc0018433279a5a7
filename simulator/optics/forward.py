"""What a window was made with: the spot model's optics and numerics and the detector's noise, in one value.

:class:`ForwardModel` is the one description shared by the synthetic data set
(:class:`simulator.dataset.DatasetConfig` takes its defaults from here), the estimators that model the
optics or the noise (``mle``, the model-corrected ``*-mc``: ``Estimator.from_forward``), the Cramer-Rao
bound (:func:`estimator.bound.crlb` accepts one as ``model``) and the evaluation and spacing rosters.
Its defaults are those of the synthetic data set; they are declared here and nowhere else.

Its dictionary (:meth:`ForwardModel.to_dict`) uses the keys and value formats of a data set manifest's
``config`` (``pixels_per_lambda_f_over_d``, ``w0_over_r``, ``window``, ``stop``, ``numerics``,
``background_e``, ``read_noise_e``, and ``adc``, ``background_e_range``, ``read_noise_e_range`` only when
set), so :meth:`ForwardModel.from_dict` reads a manifest's ``config`` or a checkpoint's ``optics`` as
they are stored (other keys are ignored, missing ones take the defaults).

Windows are in photo-electrons: with an ADC the data set stores each digitised window converted back to
electrons, ``(code - offset) * gain``, and its effective Gaussian noise is
:attr:`ForwardModel.effective_read_noise_e`, ``sqrt(sigma_r^2 + g^2 / 12)``.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from .. import validate
from ..detector.snr import DEFAULT_BACKGROUND_E, DEFAULT_READ_NOISE_E
from .numerics import Numerics

__all__ = ["ForwardModel", "OPTICS_KEYS", "NOISE_KEYS", "check_noise", "detector_of", "effective_read_noise", "scene_noise"]

OPTICS_KEYS: tuple[str, ...] = ("pixels_per_lambda_f_over_d", "w0_over_r", "window", "stop")
"""The spot model's optics, keyword names of :class:`simulator.optics.SpotModel` and of the estimators."""

NOISE_KEYS: tuple[str, ...] = ("background_e", "read_noise_e", "adc", "background_e_range", "read_noise_e_range")
"""The detector's noise (``adc`` and the ranges are optional: absent from the dictionary when ``None``)."""

_OPTIONAL = ("adc", "background_e_range", "read_noise_e_range")


def check_noise(background_e: Any, read_noise_e: Any, adc: Any = None, background_e_range: Any = None,
                read_noise_e_range: Any = None) -> tuple[Any, Any, Any]:
    """Validate the noise settings; return ``(adc, background_e_range, read_noise_e_range)`` normalised
    (``(float, int, float)`` and ``(float, float)`` tuples, or ``None``).

    Raises
    ------
    simulator.errors.UsageError
        Naming the setting and its allowed range (:mod:`simulator.validate`).
    """
    validate.number("background_e", background_e, 0.0, 1e9, high_open=True)
    validate.number("read_noise_e", read_noise_e, 0.0, 1e6, high_open=True)
    ranges = []
    for name, value, top in (("background_e_range", background_e_range, 1e6),
                             ("read_noise_e_range", read_noise_e_range, 1e4)):
        ranges.append(None if value is None else validate.number_range(name, value, 0.0, top))
    if adc is not None:
        try:
            gain, bits, offset = adc
        except (TypeError, ValueError):
            raise validate.fail("adc", "(gain_e_per_adu, bits, offset_adu)", adc) from None
        validate.number("adc.gain_e_per_adu", gain, 0.0, 1e4, low_open=True)
        if isinstance(bits, float) and bits.is_integer():
            bits = int(bits)  # a JSON or command-line 12.0
        bits = validate.integer("adc.bits", bits, 1, 24)
        validate.number(f"adc.offset_adu (2**bits = {2 ** bits})", offset, 0.0, 2.0 ** bits, high_open=True)
        adc = (float(gain), int(bits), float(offset))
    return adc, ranges[0], ranges[1]


def detector_of(read_noise_e: float, adc: tuple[float, int, float] | None):
    """The detector pipeline of one window: shot and read noise, then (with ``adc``) gain and ADC."""
    from ..detector.stages import Adc, DetectorNoise, Gain, ReadNoise, ShotNoise

    if adc is None:
        return DetectorNoise(shot=ShotNoise(), read=ReadNoise(read_noise_e))
    return DetectorNoise(shot=ShotNoise(), read=ReadNoise(read_noise_e), gain=Gain(adc[0], adc[2]), adc=Adc(adc[1]))


def effective_read_noise(read_noise_e, adc: tuple[float, int, float] | None):
    """Gaussian noise per pixel in e- rms: the read noise, plus the ADC's quantisation with ``adc``.

    Taken from the detector model's moments at zero signal (variance in ADU^2 times gain^2), which gives
    ``sqrt(sigma_r^2 + g^2 / 12)``. A scalar gives a float, an array an array.
    """
    r = np.asarray(read_noise_e, dtype=np.float64)
    if adc is None:
        out = r.copy()
    else:
        out = np.array([math.sqrt(float(detector_of(float(v), adc).variance(np.zeros(1))[0]) * adc[0] ** 2)
                        for v in r.ravel()]).reshape(r.shape)
    return float(out) if out.ndim == 0 else out


def scene_noise(scene: Any) -> tuple[float, float]:
    """``(background_e, effective read noise e- rms)`` of a scene's frames (:mod:`simulator.scene`): its
    background level (0 without one) and :func:`effective_read_noise` of its read noise and ADC, the
    Gaussian noise per pixel that the frames' windows carry in electrons."""
    background = scene.background.level_e if scene.background is not None else 0.0
    sigma_r = scene.noise.read.sigma_e if scene.noise is not None and scene.noise.read is not None else 0.0
    adc = scene.detector.adc
    spec = None if adc is None else (float(adc.gain_e_per_adu), int(adc.bit_depth), float(adc.offset_adu))
    return float(background), float(effective_read_noise(float(sigma_r), spec))


@dataclasses.dataclass(frozen=True)
class ForwardModel:
    """The optics, numerics and noise a window was made with (module notes); defaults: the data set's.

    Parameters
    ----------
    pixels_per_lambda_f_over_d : float
        p, detector pixels per lambda f / D, in (0.05, 100] (data set: 1.5).
    w0_over_r : float
        Gaussian beam radius at the pupil (1/e amplitude) over the pupil radius, in (0.01, 100] (data set: 0.4).
    window : int
        Window size in pixels, 4 to 512 (data set: 32).
    stop : bool
        Hard aperture stop at the pupil radius (data set: none).
    numerics : Numerics
        Spot-model accuracy knobs (data set: ``Numerics()``).
    background_e : float
        Expected background e- per pixel, >= 0 (``simulator.detector.snr.DEFAULT_BACKGROUND_E``).
    read_noise_e : float
        Read noise sigma_r, e- rms, >= 0 (``DEFAULT_READ_NOISE_E``); without an ADC also the effective
        Gaussian noise of the windows.
    adc : (float, int, float) or None
        ``(gain_e_per_adu, bits, offset_adu)`` of a digitised window (stored back in electrons), or none.
    background_e_range, read_noise_e_range : (float, float) or None
        Where each window drew its own background / read noise uniformly in this range (a data set's
        ``background_e_range`` / ``read_noise_e_range``); the fixed value is then not used.
    """

    pixels_per_lambda_f_over_d: float = 1.5
    w0_over_r: float = 0.4
    window: int = 32
    stop: bool = False
    numerics: Numerics = dataclasses.field(default_factory=Numerics)
    background_e: float = DEFAULT_BACKGROUND_E
    read_noise_e: float = DEFAULT_READ_NOISE_E
    adc: tuple[float, int, float] | None = None
    background_e_range: tuple[float, float] | None = None
    read_noise_e_range: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        validate.number("pixels_per_lambda_f_over_d", self.pixels_per_lambda_f_over_d, 0.05, 100.0, low_open=True)
        validate.number("w0_over_r", self.w0_over_r, 0.01, 100.0, low_open=True)
        object.__setattr__(self, "window", validate.integer("window", self.window, 4, 512))
        object.__setattr__(self, "stop", validate.flag("stop", self.stop))
        validate.instance("numerics", self.numerics, Numerics)
        adc, bg_range, rn_range = check_noise(self.background_e, self.read_noise_e, self.adc,
                                              self.background_e_range, self.read_noise_e_range)
        object.__setattr__(self, "adc", adc)
        object.__setattr__(self, "background_e_range", bg_range)
        object.__setattr__(self, "read_noise_e_range", rn_range)

    # ------------------------------------------------------------------------------------------
    @property
    def effective_read_noise_e(self) -> float | None:
        """Gaussian noise per pixel of the windows, e- rms: the read noise plus the ADC's quantisation,
        ``sqrt(sigma_r^2 + g^2 / 12)`` (``None`` where each window drew its own read noise)."""
        if self.read_noise_e_range is not None:
            return None
        return effective_read_noise(self.read_noise_e, self.adc)

    def optics(self) -> dict[str, Any]:
        """``{pixels_per_lambda_f_over_d, w0_over_r, window, stop}``: the keywords of the spot model's optics."""
        return {key: getattr(self, key) for key in OPTICS_KEYS}

    def spot_model(self) -> Any:
        """The :class:`simulator.optics.SpotModel` of these optics and numerics."""
        from .spot import SpotModel

        return SpotModel(self.pixels_per_lambda_f_over_d, self.w0_over_r, window=self.window, stop=self.stop,
                         numerics=self.numerics)

    def detector(self, read_noise_e: float | None = None) -> Any:
        """The detector pipeline (:class:`simulator.detector.stages.DetectorNoise`) of one window: shot and
        read noise (``read_noise_e``, default this model's), then with ``adc`` the gain and the ADC."""
        return detector_of(float(self.read_noise_e if read_noise_e is None else read_noise_e), self.adc)

    # ------------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The keys and value formats of a data set manifest's ``config`` (``adc`` and the ranges only
        when set, as lists)."""
        d: dict[str, Any] = {key: getattr(self, key) for key in OPTICS_KEYS}
        d["background_e"] = self.background_e
        d["read_noise_e"] = self.read_noise_e
        d["numerics"] = dataclasses.asdict(self.numerics)
        for key in _OPTIONAL:
            value = getattr(self, key)
            if value is not None:
                d[key] = list(value)
        return d

    @classmethod
    def from_dict(cls, values: Any) -> "ForwardModel":
        """The forward model of a data set manifest's ``config``, a checkpoint's ``optics`` or
        :meth:`to_dict`'s output; keys other than the fields are ignored, missing ones take the defaults.
        A ``ForwardModel`` is returned as it is, and an object with a ``forward_model`` (a
        :class:`simulator.dataset.DatasetConfig`) gives that."""
        if isinstance(values, ForwardModel):
            return values
        if isinstance(getattr(values, "forward_model", None), ForwardModel):
            return values.forward_model
        v = {f.name: values[f.name] for f in dataclasses.fields(cls) if f.name in values}
        if isinstance(v.get("numerics"), dict):
            v["numerics"] = Numerics(**v["numerics"])
        for key in _OPTIONAL:
            if v.get(key) is not None:
                v[key] = tuple(v[key])
        return cls(**v)
