"""Full-frame rendering of the wedge bench: pointing, trace, wave-optics spot windows, detector stages.

Frame ``i`` of a scene, in this fixed order (``docs/rendering.md``):

1. **Streams**: ``frame_rng(seed, i).spawn(3)`` gives three independent generators, always in this
   order and whatever the scene declares: ``jitter``, ``vibration``, ``detector``. Turning one effect
   on or off never changes the draws of another.
2. **Pointing** (:mod:`.pointing`): beam tilt from ``[jitter]`` (drift + Gaussian), wedge or receiver
   tilt from ``[vibration]``.
3. **Trace** (:func:`simulator.geometry.trace`) with those tilts: every spot's paraxial point (frame px,
   float64), relative power, local Seidel vector and aberration azimuth.
4. **Windows**: one batched :class:`~simulator.optics.SpotModel` call renders a ``[psf].window_px``
   window per spot, centred at its sub-pixel position (:mod:`.placement`), times the spot's
   photo-electrons ``relative_power * laser.signal_e``.
5. **Expected frame**: the windows are added into a zero ``(height_px, width_px)`` float64 frame at their
   integer origins. Only the windows are wave optics; every other pixel is exactly 0 here.
6. **Detector** (:func:`.detector.apply_detector`): the declared stages of
   ``scene.detector_noise_tables()`` in their fixed order, from the ``detector`` stream.

The truth (:func:`.truth.frame_truth`) records what went in.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..campaign import frame_rng
from ..detector import DetectorNoise
from ..geometry import TraceResult, trace
from ..optics import Numerics, SpotModel
from ..scene import Scene, load_scene
from .detector import apply_detector
from .memory import check_frame_memory
from .placement import place_windows, window_origins
from .pointing import FrameTilts, draw_tilts
from .truth import frame_truth

__all__ = ["FrameRenderer", "SpotWindows", "STREAMS"]

#: Names of the per-frame streams, in the order ``frame_rng(seed, i).spawn(len(STREAMS))`` returns them.
STREAMS = ("jitter", "vibration", "detector")


@dataclass(frozen=True)
class SpotWindows:
    """The rendered windows of one frame's spots, in the trace's spot order.

    Attributes
    ----------
    intensity : numpy.ndarray, (B, W, W) float64
        Pixel-integrated intensity of each spot (sums to its energy fraction in the window).
    origins : numpy.ndarray, (B, 2) int64
        Frame pixel ``(x0, y0)`` of each window's pixel ``[0, 0]``.
    centres : numpy.ndarray, (B, 2) float64
        Paraxial point of each spot in window px (``position - origin``).
    power_e : numpy.ndarray, (B,) float64
        Photo-electrons of each whole spot, ``relative_power * laser.signal_e``.
    """

    intensity: np.ndarray
    origins: np.ndarray
    centres: np.ndarray
    power_e: np.ndarray


class FrameRenderer:
    """Renders frame ``i`` of a scene: ``renderer(i) -> (image float32 [row, col], truth dict)``.

    Parameters
    ----------
    scene : Scene
        The bench (with any overrides already applied).
    numerics : Numerics, optional
        Accuracy knobs of the spot model (default ``Numerics()``).

    Notes
    -----
    The spot model (Dr.Jit kernels) is built on first use and dropped when the renderer is pickled,
    so a renderer travels to process-pool or Dask workers as plain data (the scene, the numerics and
    the detector stages) and each worker builds its own model once. The Mitsuba scene of the tracer is
    likewise built once per process by :func:`simulator.geometry.trace`.
    """

    def __init__(self, scene: Scene, numerics: Numerics | None = None) -> None:
        if not isinstance(scene, Scene):
            raise ValueError(f"scene must be a simulator.scene.Scene, got {type(scene).__name__}")
        if numerics is not None and not isinstance(numerics, Numerics):
            raise ValueError(f"numerics must be a simulator.optics.Numerics, got {type(numerics).__name__}")
        self.scene = scene
        self.numerics = numerics if numerics is not None else Numerics()
        self.noise = DetectorNoise.from_tables(scene.detector_noise_tables())
        self.window = scene.psf.window_px
        self._model: SpotModel | None = None
        self._memory_checked = False

    @classmethod
    def from_file(cls, path: str | Path, overrides: Any = None, numerics: Numerics | None = None
                  ) -> "FrameRenderer":
        """Renderer of the scene file ``path`` with dotted ``overrides`` (see :func:`load_scene`)."""
        return cls(load_scene(path, overrides), numerics)

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_model"] = None
        state["_memory_checked"] = False
        return state

    @property
    def model(self) -> SpotModel:
        """The spot model, built on first use: ``scene.psf_sampling()``, ``[psf].window_px``, ``[stop]``."""
        if self._model is None:
            p, w0_over_r = self.scene.psf_sampling()
            self._model = SpotModel(p, w0_over_r, window=self.window, stop=self.scene.stop is not None,
                                    numerics=self.numerics)
        return self._model

    @property
    def seed(self) -> int:
        """The campaign seed, ``sequence.seed``."""
        return self.scene.sequence.seed

    @property
    def compression(self) -> str:
        """EXR compression for this scene's frames: ``PIZ`` for integer ADC codes, else ``ZIP``.

        Both are lossless; PIZ writes 12-bit ADC frames faster and smaller, ZIP is the faster of the two
        on non-integer float frames (``docs/campaigns.md``).
        """
        return "PIZ" if self.scene.detector.adc is not None else "ZIP"

    # -- the steps of one frame, in order ---------------------------------------------------------
    def streams(self, index: int) -> dict[str, np.random.Generator]:
        """The frame's independent generators by name (:data:`STREAMS`), from ``frame_rng(seed, index)``."""
        return dict(zip(STREAMS, frame_rng(self.seed, index).spawn(len(STREAMS))))

    def tilts(self, index: int, streams: dict[str, np.random.Generator]) -> FrameTilts:
        """Beam, wedge and receiver tilts of frame ``index`` (:func:`.pointing.draw_tilts`)."""
        return draw_tilts(self.scene, index, streams["jitter"], streams["vibration"])

    def trace(self, tilts: FrameTilts) -> TraceResult:
        """The spots for these tilts (:func:`simulator.geometry.trace`)."""
        return trace(self.scene, beam_tilt=tilts.beam_tilt_rad, wedge_tilt=tilts.wedge_tilt_rad,
                     receiver_tilt=tilts.receiver_tilt_rad)

    def spot_windows(self, traced: TraceResult) -> SpotWindows:
        """Render every traced spot's window in one batched spot-model call."""
        spots = traced.spots
        positions = np.array([(s.x_px, s.y_px) for s in spots], dtype=np.float64)
        origins, centres = window_origins(positions, self.window)
        seidel = np.array([s.seidel_rad for s in spots], dtype=np.float64)
        azimuth = np.array([s.seidel_azimuth_rad for s in spots], dtype=np.float64)
        intensity = self.model(seidel, centres, azimuth)
        power = np.array([s.relative_power for s in spots], dtype=np.float64) * self.scene.laser.signal_e
        return SpotWindows(intensity=intensity, origins=origins, centres=centres, power_e=power)

    def expected_frame(self, windows: SpotWindows) -> tuple[np.ndarray, np.ndarray]:
        """``(expected_e, lit)``: the spots' expected photo-electrons (float64 ``[row, col]``) and the
        mask of window pixels; exactly 0 outside the mask.

        The first call in a process checks that a frame fits in the memory available
        (:func:`.memory.check_frame_memory`, :class:`~.memory.FrameTooLargeError` otherwise).
        """
        det = self.scene.detector
        if not getattr(self, "_memory_checked", False):
            check_frame_memory(det.height_px, det.width_px)
            self._memory_checked = True
        frame = np.zeros((det.height_px, det.width_px), dtype=np.float64)
        lit = place_windows(frame, windows.intensity, windows.origins, windows.power_e)
        return frame, lit

    def detect(self, expected_e: np.ndarray, lit: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The declared detector stages on the expected frame (:func:`.detector.apply_detector`), float32."""
        return apply_detector(self.noise, expected_e, lit, rng)

    def render(self, index: int) -> tuple[np.ndarray, dict[str, Any]]:
        """Frame ``index``: image float32 ``[row, col]`` in ``noise.unit`` and its truth (see module notes)."""
        streams = self.streams(index)
        tilts = self.tilts(index, streams)
        traced = self.trace(tilts)
        windows = self.spot_windows(traced)
        expected, lit = self.expected_frame(windows)
        image = self.detect(expected, lit, streams["detector"])
        return image, frame_truth(self.scene, index, tilts, traced, windows, self.noise.unit)

    __call__ = render
