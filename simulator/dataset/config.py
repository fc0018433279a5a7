"""Configuration of the synthetic data set (paper Section 2.2 and Table 1), frozen and validated."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from .. import validate
from ..optics import Numerics
from ..optics.forward import ForwardModel, check_noise, detector_of, effective_read_noise

__all__ = ["DatasetConfig", "SPLITS", "detector_of", "effective_read_noise"]

_DATASET = ForwardModel()  # the one place holding the data set's optics and noise defaults

SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class DatasetConfig:
    """What the data set draws and how the spots are sampled.

    Parameters
    ----------
    n : int
        Total samples (>= 3), split by ``split_fractions`` (train, val, test; paper 7 : 1.5 : 1.5).
    seed : int
        Master seed (>= 0); sample ``i`` draws only from ``SeedSequence([seed, i])``.
    seidel_range_rad : float
        Each Seidel coefficient is uniform in ``[-seidel_range_rad, +seidel_range_rad]`` (paper: 4 pi).
    snr_db_range : (float, float)
        Peak SNR (``simulator.detector.snr``) uniform in this range, dB (paper: 5 to 30).
    translation_px : float
        Truth position uniform within +- this of the window centre ``(window - 1) / 2`` per axis.
    window : int
        Window size, pixels (paper: 32).
    pixels_per_lambda_f_over_d, w0_over_r, stop
        Spot sampling (see ``docs/dataset.md`` for why the paper's physical numbers are not used).
    background_e, read_noise_e : float
        Background e- per pixel and read noise e- rms (``docs/noise.md``).

    The optics, numerics and noise defaults are those of :class:`simulator.optics.ForwardModel`, and
    :attr:`forward_model` is the forward model of the set's windows.
    shard_size : int
        Samples per shard file.
    numerics : Numerics
        Spot-model accuracy knobs.
    background_e_range : (float, float) or None
        When given, each sample's background (e- per pixel) is uniform in this range (0 <= lo <= hi <= 1e6)
        and ``background_e`` is not used.
    read_noise_e_range : (float, float) or None
        When given, each sample's read noise (e- rms) is uniform in this range (0 <= lo <= hi <= 1e4) and
        ``read_noise_e`` is not used.
    adc : (float, int, float) or None
        ``(gain_e_per_adu, bits, offset_adu)``: digitise each window (``e / gain + offset``, rounded and
        clipped to ``[0, 2**bits - 1]``) and store it converted back to electrons,
        ``(code - offset) * gain``. The stored ``read_noise_e`` is then the effective Gaussian noise
        ``sqrt(sigma_r^2 + gain^2 / 12)``, and the SNR is defined with it.
    random_azimuth : bool
        Draw each sample's field azimuth uniform in ``[0, 2 pi)`` and render the aberrations rotated by it
        (the shards then hold ``azimuth_rad``); ``False`` (the paper's set) renders every spot at azimuth 0.
    azimuth_rad : float or None
        One field azimuth (rad, finite) for every sample, without a random draw (the shards then hold
        ``azimuth_rad``, the priors stay in the field frame); for measuring an estimator at a given field
        point. Not with ``random_azimuth``. ``None`` (default): azimuth 0 or the random draw.

    The last four default to the paper's set; at their defaults they draw nothing and are absent from
    :meth:`to_dict`, so the paper's set keeps the same random streams and the same manifest bytes.
    """

    n: int = 50_000
    seed: int = 0
    split_fractions: tuple[float, float, float] = (0.7, 0.15, 0.15)
    seidel_range_rad: float = 4 * math.pi
    snr_db_range: tuple[float, float] = (5.0, 30.0)
    translation_px: float = 5.0
    window: int = _DATASET.window
    pixels_per_lambda_f_over_d: float = _DATASET.pixels_per_lambda_f_over_d
    w0_over_r: float = _DATASET.w0_over_r
    stop: bool = _DATASET.stop
    background_e: float = _DATASET.background_e
    read_noise_e: float = _DATASET.read_noise_e
    shard_size: int = 5_000
    numerics: Numerics = field(default_factory=Numerics)
    background_e_range: tuple[float, float] | None = None
    read_noise_e_range: tuple[float, float] | None = None
    adc: tuple[float, int, float] | None = None
    random_azimuth: bool = False
    azimuth_rad: float | None = None

    def __post_init__(self) -> None:
        validate.integer("n", self.n, 3, 10_000_000)
        validate.integer("seed", self.seed, 0)
        fractions = tuple(self.split_fractions)
        if len(fractions) != 3 or abs(sum(validate.number(f"split_fractions[{i}]", f, 0.0, 1.0, low_open=True,
                                                          high_open=True)
                                          for i, f in enumerate(fractions)) - 1) > 1e-9:
            raise validate.fail("split_fractions", "three numbers in (0, 1) summing to 1", self.split_fractions)
        validate.number("seidel_range_rad", self.seidel_range_rad, 0.0, 100.0, low_open=True)
        validate.number_range("snr_db_range", self.snr_db_range, -20.0, 80.0)
        validate.integer("window", self.window, 4, 512)
        validate.number("translation_px", self.translation_px, 0.0, self.window / 2, high_open=True)
        adc, background_e_range, read_noise_e_range = check_noise(
            self.background_e, self.read_noise_e, self.adc, self.background_e_range, self.read_noise_e_range)
        validate.integer("shard_size", self.shard_size, 1)
        object.__setattr__(self, "background_e_range", background_e_range)
        object.__setattr__(self, "read_noise_e_range", read_noise_e_range)
        object.__setattr__(self, "adc", adc)
        validate.flag("random_azimuth", self.random_azimuth)
        if self.azimuth_rad is not None:
            object.__setattr__(self, "azimuth_rad", validate.number("azimuth_rad", self.azimuth_rad))
            if self.random_azimuth:
                raise validate.fail("azimuth_rad", "None with random_azimuth (the two exclude each other: give "
                                    "one fixed azimuth or random azimuths)", self.azimuth_rad)

    def split_sizes(self) -> dict[str, int]:
        """Samples per split; rounding leftovers go to train."""
        val = int(round(self.n * self.split_fractions[1]))
        test = int(round(self.n * self.split_fractions[2]))
        return {"train": self.n - val - test, "val": val, "test": test}

    @property
    def effective_read_noise_e(self) -> float | None:
        """Fixed read noise plus ADC quantisation, ``sqrt(sigma_r^2 + g^2 / 12)`` e- rms (None with a range)."""
        if self.read_noise_e_range is not None:
            return None
        return effective_read_noise(self.read_noise_e, self.adc)

    @property
    def forward_model(self) -> ForwardModel:
        """The :class:`simulator.optics.ForwardModel` of the set's windows: its optics, numerics and noise."""
        return ForwardModel(pixels_per_lambda_f_over_d=self.pixels_per_lambda_f_over_d, w0_over_r=self.w0_over_r,
                            window=self.window, stop=self.stop, numerics=self.numerics,
                            background_e=self.background_e, read_noise_e=self.read_noise_e, adc=self.adc,
                            background_e_range=self.background_e_range, read_noise_e_range=self.read_noise_e_range)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["split_fractions"] = list(self.split_fractions)
        d["snr_db_range"] = list(self.snr_db_range)
        for name in ("background_e_range", "read_noise_e_range", "adc"):
            if d[name] is None:
                del d[name]
            else:
                d[name] = list(d[name])
        if not d["random_azimuth"]:
            del d["random_azimuth"]
        if d["azimuth_rad"] is None:
            del d["azimuth_rad"]
        return d

    @classmethod
    def from_dict(cls, values: dict) -> "DatasetConfig":
        """Inverse of :meth:`to_dict` (a manifest's ``config``)."""
        v = dict(values)
        v["numerics"] = Numerics(**v["numerics"])
        for name in ("split_fractions", "snr_db_range", "background_e_range", "read_noise_e_range", "adc"):
            if v.get(name) is not None:
                v[name] = tuple(v[name])
        return cls(**v)
