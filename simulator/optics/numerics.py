"""Accuracy knobs of the spot model, kept apart from the optics (GalSim's ``GSParams`` idea).

The defaults were chosen from the accuracy-versus-time benchmark
(``scripts/bench_spot_accuracy.py``, results in ``docs/benchmarks/spot-accuracy-vs-time.md``).
"""
from __future__ import annotations

from dataclasses import dataclass

from .. import validate

__all__ = ["Numerics", "SUBPIXEL_RULES", "DTYPES", "PUPIL_LADDER"]

SUBPIXEL_RULES = ("gauss-legendre", "midpoint")
DTYPES = ("float32", "float64")
#: Pupil grids tried by ``Numerics(pupil_samples="auto")``, smallest first (the data set's 96 among them).
PUPIL_LADDER = (64, 96, 128, 192, 256)


@dataclass(frozen=True)
class Numerics:
    """Numerical parameters of :class:`simulator.optics.SpotModel`.

    Parameters
    ----------
    pupil_samples : int or "auto"
        N, samples across the pupil grid per axis (8 to 1024). Without a stop the grid spans the
        Gaussian out to ``tail_amplitude``; with a stop it spans the unit disc. ``"auto"``: the spot model
        takes the smallest grid of :data:`PUPIL_LADDER` that passes its alias checks (the window's
        field of view at construction, then each call's aberrations at ``alias_tolerance``), moving up
        the ladder when a call needs it and keeping that grid (``SpotModel.pupil_samples`` says which);
        a spot no grid of the ladder can sample raises ``SamplingError``. The default stays 96, the
        data set's (its frames depend on it).
    subpixel : int
        q, sample nodes per pixel and axis for the pixel integral (1 to 16).
    subpixel_rule : {"gauss-legendre", "midpoint"}
        Gauss-Legendre nodes integrate the band-limited intensity far faster than a midpoint grid.
    dtype : {"float32", "float64"}
        Precision of the Dr.Jit evaluation.  float32 keeps the pixel values to ~1e-6 of the peak; the
        returned array is float64 either way (the benchmark measures the difference).
    tail_amplitude : float
        Without a stop, the pupil grid ends where the Gaussian amplitude ``exp(-r^2/w0^2)`` falls to this
        value (energy beyond it ``tail_amplitude**2``).
    alias_tolerance : float
        Largest allowed fraction of the pupil energy whose light, by its local phase gradient, would
        land outside the alias-free field of the pupil sampling; above it the model raises.  Aliased
        light lands somewhere in the window, so it moves a centroid by at most about ``window / 2``
        times this fraction: the benchmark measured 7.5e-6 px for a fraction of 1.7e-7 and 7.8e-5 px
        for 4.3e-6, so 1e-6 keeps the aliasing error near 2e-5 px, within the 1e-4 px target.
    batch_size : int
        Spots evaluated per Dr.Jit launch (memory bound: about ``batch_size * N^2 * 40`` bytes).
    """

    pupil_samples: int = 96
    subpixel: int = 2
    subpixel_rule: str = "gauss-legendre"
    dtype: str = "float32"
    tail_amplitude: float = 1e-6
    alias_tolerance: float = 1e-6
    batch_size: int = 1024

    def __post_init__(self) -> None:
        if self.pupil_samples != "auto":
            validate.integer("pupil_samples", self.pupil_samples, 8, 1024)
        validate.integer("subpixel", self.subpixel, 1, 16)
        validate.integer("batch_size", self.batch_size, 1, 1 << 20)
        validate.choice("subpixel_rule", self.subpixel_rule, SUBPIXEL_RULES)
        validate.choice("dtype", self.dtype, DTYPES)
        validate.number("tail_amplitude", self.tail_amplitude, 0.0, 0.1, low_open=True)
        validate.number("alias_tolerance", self.alias_tolerance, 0.0, 1.0, low_open=True)
