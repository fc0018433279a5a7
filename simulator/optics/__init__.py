"""Wave optics of one spot: pupil sampling, Seidel phase and the Dr.Jit matrix Fourier transform."""
from .forward import ForwardModel
from .numerics import Numerics
from .pupil import window_frame_seidel
from .spot import SamplingError, SpotModel

__all__ = ["ForwardModel", "Numerics", "SpotModel", "SamplingError", "window_frame_seidel"]
