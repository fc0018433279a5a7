"""The detector: noise model (shot, read, gain, ADC, saturation) and the signal-to-noise definition.

See ``docs/noise.md`` for the model, the fixed order of its stages and the SNR convention.
"""
from .noise import (
    MAX_ADC_BITS,
    MAX_EXPECTED_E,
    clip_full_well,
    electrons_to_adu,
    expected_electrons,
    poisson_gaussian_mean,
    poisson_gaussian_variance,
    quantise_adc,
    read_noise,
    shot_noise,
)
from .snr import (
    DEFAULT_BACKGROUND_E,
    DEFAULT_READ_NOISE_E,
    peak_fraction_of,
    peak_snr,
    photons_for_snr,
    snr_db_of,
    total_snr_db_of,
)
from .stages import STAGE_TYPES, Adc, Background, DetectorNoise, FullWell, Gain, ReadNoise, ShotNoise

__all__ = [
    "Adc",
    "Background",
    "DEFAULT_BACKGROUND_E",
    "DEFAULT_READ_NOISE_E",
    "DetectorNoise",
    "FullWell",
    "Gain",
    "MAX_ADC_BITS",
    "MAX_EXPECTED_E",
    "ReadNoise",
    "STAGE_TYPES",
    "ShotNoise",
    "clip_full_well",
    "electrons_to_adu",
    "expected_electrons",
    "peak_fraction_of",
    "peak_snr",
    "photons_for_snr",
    "poisson_gaussian_mean",
    "poisson_gaussian_variance",
    "quantise_adc",
    "read_noise",
    "shot_noise",
    "snr_db_of",
    "total_snr_db_of",
]
