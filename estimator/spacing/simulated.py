"""The simulated double-spot test (paper Section 3.2): two spots a fixed distance apart, each with its own
aberration, moving together from frame to frame.

Sequence (all draws from one explicit ``numpy.random.Generator``, in this order):

1. Seidel vectors: one per spot, **drawn once per sequence** (a bench's aberrations are static over a
   sequence), each coefficient uniform in ``[-seidel_range_rad, seidel_range_rad]`` (the synthetic data
   set's distribution with a narrower default range, pi), in the window frame (azimuth 0), unless given
   explicitly in ``seidel_rad``.
2. Displacements: per frame one common ``(dx, dy)`` for both spots, uniform in
   ``[-displacement_px, displacement_px]`` per axis or Gaussian with that sigma. The front spot's paraxial
   point is ``front_xy + d``, the rear's ``front_xy + (spacing_px, 0) + d``: the true spacing is
   ``spacing_px`` along +x in every frame.
3. Noise: Poisson shot noise of ``signal * I + background`` then Gaussian read noise
   (:mod:`simulator.detector.noise`), per window in C order.

Windows are ``window`` px wide, cut as the renderer places them: origin ``round(p - (window - 1) / 2)``,
so each spot lies within half a pixel of the window centre. Each spot's total signal is set once so that
its peak SNR (``simulator.detector.snr``, peak pixel at the window centre) is ``snr_db``. The spot model
runs in float32 inside Dr.Jit (float64 out; ~1e-6 px effect on positions), every sum in float64.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from estimator.spacing.roster import Optics, Roster, build_roster
from estimator.spacing.sequence import SequenceResult, evaluate_sequence
from simulator import validate

__all__ = ["DEFAULT_SNR_SWEEP_DB", "SimulatedConfig", "SimulatedSequence", "make_sequence", "run_simulated"]

DEFAULT_SNR_SWEEP_DB = (10.0, 20.0, 30.0)


@dataclasses.dataclass(frozen=True)
class SimulatedConfig:
    """Parameters of the simulated double-spot test (module notes); every field is validated.

    Attributes
    ----------
    n_frames : int
        Frames, >= 2 (paper: 200).
    spacing_px : float
        True spacing along +x, px, in [window, 1000] (paper: 49).
    displacement : str
        ``"uniform"`` or ``"gaussian"``.
    displacement_px : float
        Half-width (uniform) or sigma (Gaussian) of the common displacement per axis, px, in [0, 8].
    snr_db : float
        Peak SNR of each spot, dB, in [-10, 60].
    noise : bool
        False: noiseless expected images (for exactness tests).
    seidel_range_rad : float
        Range of the once-per-sequence Seidel draw, rad, in [0, 4 pi].
    seidel_rad : tuple or None
        Explicit ``((S1..S5) front, (S1..S5) rear)`` in rad instead of the draw.
    background_e, read_noise_e : float
        Background e- per pixel and read noise e- rms (data set: 2 and 3), >= 0.
    front_xy : tuple
        Mean frame position of the front spot's paraxial point, px.
    optics : Optics
        Spot-model sampling (data set: p = 1.5, w0/R = 0.4, window 32, no stop); its ``read_noise_e``
        is replaced by this config's.
    """

    n_frames: int = 200
    spacing_px: float = 49.0
    displacement: str = "uniform"
    displacement_px: float = 2.0
    snr_db: float = 20.0
    noise: bool = True
    seidel_range_rad: float = math.pi
    seidel_rad: tuple | None = None
    background_e: float = 2.0
    read_noise_e: float = 3.0
    front_xy: tuple[float, float] = (1000.0, 1000.0)
    optics: Optics = Optics()

    def __post_init__(self) -> None:
        validate.integer("n_frames", self.n_frames, 2, 100_000)
        for name, lo, hi in (("spacing_px", self.optics.window, 1000.0), ("displacement_px", 0.0, 8.0),
                             ("snr_db", -10.0, 60.0), ("seidel_range_rad", 0.0, 4 * math.pi),
                             ("background_e", 0.0, 1e6), ("read_noise_e", 0.0, 1e4)):
            validate.number(name, getattr(self, name), lo, hi)
        validate.choice("displacement", self.displacement, ("uniform", "gaussian"))
        if self.seidel_rad is not None and validate.array("seidel_rad", self.seidel_rad).shape != (2, 5):
            raise validate.fail("seidel_rad", "a (2, 5) array of finite radians (front, rear)", self.seidel_rad)
        if validate.array("front_xy", self.front_xy).shape != (2,):
            raise validate.fail("front_xy", "two finite numbers (frame px)", self.front_xy)

    @property
    def model_optics(self) -> Optics:
        """The optics with this config's read noise (what the MLE assumes)."""
        return dataclasses.replace(self.optics, read_noise_e=float(self.read_noise_e))


@dataclasses.dataclass(frozen=True)
class SimulatedSequence:
    """A simulated sequence, batched as ``2F`` windows ``front_0, rear_0, front_1, ...``.

    Attributes
    ----------
    windows : (2F, W, W) float64 e-;  origins : (2F, 2) frame px of pixel [0, 0];  truth : (F, 2, 2) px;
    seidel : (2, 5) rad (front, rear);  signal_e : (2,) total e- per spot;  local : (2F, 2) window px.
    """

    windows: np.ndarray
    origins: np.ndarray
    truth: np.ndarray
    seidel: np.ndarray
    signal_e: np.ndarray
    local: np.ndarray

    @property
    def priors(self) -> np.ndarray:
        """``(2F, 5)`` exact priors in the window frame."""
        return np.tile(self.seidel, (self.truth.shape[0], 1))


def make_sequence(config: SimulatedConfig, rng: np.random.Generator, model: Any = None) -> SimulatedSequence:
    """Draw and render one sequence (module notes); ``model`` a matching ``SpotModel`` or ``None``."""
    from simulator.detector.noise import read_noise, shot_noise
    from simulator.detector.snr import peak_fraction_of, photons_for_snr
    from simulator.optics import SpotModel

    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng: {rng!r} must be a numpy.random.Generator")
    o = config.optics
    model = model or SpotModel(o.pixels_per_lambda_f_over_d, o.w0_over_r, window=o.window, stop=o.stop)
    r = config.seidel_range_rad
    drawn = rng.uniform(-r, r, (2, 5))
    seidel = drawn if config.seidel_rad is None else np.asarray(config.seidel_rad, dtype=np.float64)
    f, w = config.n_frames, o.window
    if config.displacement == "uniform":
        d = rng.uniform(-config.displacement_px, config.displacement_px, (f, 2))
    else:
        d = rng.normal(0.0, config.displacement_px, (f, 2))
    base = np.array([np.asarray(config.front_xy, dtype=np.float64),
                     np.asarray(config.front_xy, dtype=np.float64) + [config.spacing_px, 0.0]])
    truth = base[None] + d[:, None, :]
    flat = truth.reshape(2 * f, 2)
    origins = np.round(flat - (w - 1) / 2.0)
    local = flat - origins
    seidel_b = np.tile(seidel, (f, 1))
    intensity = model(seidel_b, local)
    centred = model(seidel, np.full((2, 2), (w - 1) / 2.0))
    signal = photons_for_snr(config.snr_db, peak_fraction_of(centred), config.background_e, config.read_noise_e)
    expected = np.tile(signal, f)[:, None, None] * intensity + config.background_e
    if config.noise:
        windows = read_noise(shot_noise(expected, rng), config.read_noise_e, rng)
    else:
        windows = expected
    return SimulatedSequence(windows, origins, truth, seidel, signal, local)


def _bound_covariance(config: SimulatedConfig, seq: SimulatedSequence, model: Any) -> np.ndarray:
    from estimator.bound import crlb

    f = seq.truth.shape[0]
    bound = crlb(seq.priors, seq.local, np.tile(seq.signal_e, f), config.background_e, config.read_noise_e,
                 model=model)
    return bound.covariance[:, :2, :2]


def run_simulated(config: SimulatedConfig, rng: np.random.Generator, roster: Roster | None = None,
                  model: Any = None) -> tuple[SequenceResult, SimulatedSequence]:
    """Make one sequence and run every estimator on it with exact priors; the bound from the CRLB.

    Returns the :class:`SequenceResult` (named ``simulated-<snr>dB``, priors ``"exact"``) and the sequence.
    """
    from simulator.optics import SpotModel

    o = config.optics
    model = model or SpotModel(o.pixels_per_lambda_f_over_d, o.w0_over_r, window=o.window, stop=o.stop)
    roster = roster or build_roster(config.model_optics)
    seq = make_sequence(config, rng, model)
    cov = _bound_covariance(config, seq, model) if config.noise else None
    label = f"simulated-{config.snr_db:g}dB" + ("" if config.noise else "-noiseless")
    result = evaluate_sequence(label, roster, seq.windows, seq.priors, np.zeros(seq.windows.shape[0]),
                               seq.origins, seq.truth, "exact", bound_cov=cov)
    return result, seq
