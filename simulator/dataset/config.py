"""Configuration of the synthetic data set (paper Section 2.2 and Table 1), frozen and validated."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from ..optics import Numerics
from ..optics.forward import ForwardModel, check_noise, detector_of, effective_read_noise

__all__ = ["DatasetConfig", "SPLITS", "detector_of", "effective_read_noise"]

_DATASET = ForwardModel()  # the one place holding the data set's optics and noise defaults

SPLITS = ("train", "val", "test")


def _positive(name: str, value: float, hi: float = math.inf) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and 0 < value <= hi):
        raise ValueError(f"{name} must be in (0, {hi}], got {value!r}")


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
        if isinstance(self.n, bool) or not isinstance(self.n, int) or not 3 <= self.n <= 10_000_000:
            raise ValueError(f"n must be an integer in [3, 10000000], got {self.n!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        fr = tuple(float(f) for f in self.split_fractions)
        if len(fr) != 3 or any(not (0 < f < 1) for f in fr) or abs(sum(fr) - 1) > 1e-9:
            raise ValueError(f"split_fractions must be three numbers in (0, 1) summing to 1, got {self.split_fractions!r}")
        _positive("seidel_range_rad", self.seidel_range_rad, 100.0)
        lo, hi = self.snr_db_range
        if not (math.isfinite(lo) and math.isfinite(hi) and -20 <= lo <= hi <= 80):
            raise ValueError(f"snr_db_range must satisfy -20 <= lo <= hi <= 80 dB, got {self.snr_db_range!r}")
        if isinstance(self.window, bool) or not isinstance(self.window, int) or not 4 <= self.window <= 512:
            raise ValueError(f"window must be an integer in [4, 512], got {self.window!r}")
        if not (isinstance(self.translation_px, (int, float)) and 0 <= self.translation_px < self.window / 2):
            raise ValueError(f"translation_px must be in [0, window/2 = {self.window / 2}), got {self.translation_px!r}")
        adc, background_e_range, read_noise_e_range = check_noise(
            self.background_e, self.read_noise_e, self.adc, self.background_e_range, self.read_noise_e_range)
        if isinstance(self.shard_size, bool) or not isinstance(self.shard_size, int) or self.shard_size < 1:
            raise ValueError(f"shard_size must be a positive integer, got {self.shard_size!r}")
        object.__setattr__(self, "background_e_range", background_e_range)
        object.__setattr__(self, "read_noise_e_range", read_noise_e_range)
        object.__setattr__(self, "adc", adc)
        if not isinstance(self.random_azimuth, bool):
            raise ValueError(f"random_azimuth must be true or false, got {self.random_azimuth!r}")
        if self.azimuth_rad is not None:
            if isinstance(self.azimuth_rad, bool) or not isinstance(self.azimuth_rad, (int, float)) \
                    or not math.isfinite(self.azimuth_rad):
                raise ValueError(f"azimuth_rad must be a finite number of radians or None, got {self.azimuth_rad!r}")
            if self.random_azimuth:
                raise ValueError("azimuth_rad and random_azimuth exclude each other: give one fixed azimuth or "
                                 "random azimuths")
            object.__setattr__(self, "azimuth_rad", float(self.azimuth_rad))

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
