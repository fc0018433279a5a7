"""Wave optics of one spot: pupil sampling, Seidel phase and the Dr.Jit matrix Fourier transform."""
from .numerics import Numerics
from .spot import SamplingError, SpotModel

__all__ = ["Numerics", "SpotModel", "SamplingError"]
