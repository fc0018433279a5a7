"""The bench pipeline of a campaign's frames: read a verified frame, detect, pair, cut the windows.

Shared by ``doublespot spacing`` (:mod:`estimator.spacing.bench`) and ``doublespot dataset-from-campaign``
(:mod:`simulator.dataset.from_campaign`). Per frame the campaign's manifest records, by index
(:func:`bench_frames`):

1. the file checked against its recorded SHA-256 and read, its truth typed
   (:meth:`simulator.campaign.model.Campaign.read_frame`); a bad frame raises
   :class:`~simulator.campaign.verified.BadFrameError` naming it, or with ``skip_bad_frames`` comes out
   as a :class:`BenchFrame` whose ``error`` holds it;
2. the frame in photo-electrons (:func:`simulator.detection.frame_to_electrons`);
3. :func:`simulator.detection.detect_spots` with the scene's parameters in e- and the window size;
4. the front and rear pair (:attr:`BenchFrame.has_pair`: both found, neither merged) and their windows
   (:meth:`BenchFrame.cut`) around the detected positions, as the estimators receive them, or around the
   paraxial truth.
"""
from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from simulator.campaign.model import Campaign, RecordedFrame
from simulator.campaign.verified import BadFrameError
from simulator.io.frame_truth import FrameTruth, SpotTruth

__all__ = ["MAIN_PATHS", "BenchFrame", "bench_frames", "detect_frame"]

MAIN_PATHS = ("front", "rear")


@dataclass(frozen=True)
class BenchFrame:
    """One recorded frame through the pipeline.

    Attributes
    ----------
    frame : RecordedFrame or None
        Which frame (``None`` for a frame given in memory to :func:`detect_frame`).
    image_e : numpy.ndarray or None
        The frame in photo-electrons, ``[row, col]`` (``None`` for a bad frame).
    truth : FrameTruth or None
        Its typed truth header.
    detection : simulator.detection.Detection or None
    error : BadFrameError or None
        Why the frame was left out (only with ``skip_bad_frames``).
    """

    frame: RecordedFrame | None
    image_e: np.ndarray | None = field(default=None, repr=False)
    truth: FrameTruth | None = field(default=None, repr=False)
    detection: Any = field(default=None, repr=False)
    error: BadFrameError | None = None

    @property
    def has_pair(self) -> bool:
        """A front and a rear spot were detected, neither merged."""
        return self.detection is not None and self.detection.has_pair

    @property
    def detected_spots(self) -> tuple[Any, Any]:
        """The detected front and rear spots."""
        return tuple(self.detection.spot(p) for p in MAIN_PATHS)

    @property
    def detected_xy(self) -> np.ndarray:
        """``(2, 2)`` float64 detected ``[x, y]`` of front and rear, frame px."""
        return np.array([[s.x_px, s.y_px] for s in self.detected_spots], dtype=np.float64)

    @property
    def truth_spots(self) -> tuple[SpotTruth, SpotTruth]:
        """The truth of the front and rear spots."""
        return self.truth.pair(MAIN_PATHS)

    @property
    def truth_xy(self) -> np.ndarray:
        """``(2, 2)`` float64 paraxial ``[x, y]`` of front and rear from the truth, frame px."""
        return np.array([s.position_px for s in self.truth_spots], dtype=np.float64)

    def cut(self, centres: str = "detected") -> tuple[np.ndarray, np.ndarray]:
        """``(windows, origins)`` of front and rear (:func:`simulator.detection.cut_windows`, the detection's
        window size) around the ``"detected"`` positions or the paraxial ``"truth"``."""
        from simulator.detection import cut_windows

        if centres not in ("detected", "truth"):
            raise ValueError(f"centres = {centres!r}: must be 'detected' or 'truth'")
        xy = self.detected_xy if centres == "detected" else self.truth_xy
        return cut_windows(self.image_e, xy, self.detection.window)


def detect_frame(image_e: np.ndarray, truth: FrameTruth | dict, params: Any, window: int = 32,
                 frame: RecordedFrame | None = None) -> BenchFrame:
    """Steps 3 and 4 of the module notes on a frame already in photo-electrons."""
    from simulator.detection import detect_spots

    return BenchFrame(frame, image_e, FrameTruth.from_dict(truth), detect_spots(image_e, params, window, unit="e"))


def bench_frames(campaign: Campaign, scene: Any, window: int = 32, frames: Sequence[RecordedFrame] | None = None,
                 skip_bad_frames: bool = False, argument: str = "CAMPAIGN_DIR",
                 note: str = "--skip-bad-frames leaves such frames out") -> Iterator[BenchFrame]:
    """Every frame of ``campaign`` (or ``frames``, by index) through the pipeline of the module notes.

    Parameters
    ----------
    campaign : Campaign
        The opened campaign folder (:meth:`simulator.campaign.model.Campaign.open`).
    scene : simulator.scene.Scene
        The scene its frames were rendered from (units, detection parameters).
    window : int
        Window side, px.
    frames : sequence of RecordedFrame, optional
        A part of ``campaign.frames`` (all by default).
    skip_bad_frames : bool
        Yield a missing, changed or unreadable frame with its ``error`` instead of raising.
    argument, note : str
        The argument named in front of a bad frame's error, and the hint after it.

    Raises
    ------
    BadFrameError
        ``ARGUMENT: <what is wrong with the file> (NOTE)``, unless ``skip_bad_frames``.
    """
    from simulator.detection import frame_to_electrons, params_from_scene

    params = params_from_scene(scene, "e")
    for frame in campaign.frames if frames is None else frames:
        try:
            adu, truth = campaign.read_frame(frame)
        except BadFrameError as error:
            if not skip_bad_frames:
                raise BadFrameError(f"{argument}: {error} ({note})", error.path) from None
            yield BenchFrame(frame, error=error)
            continue
        yield detect_frame(frame_to_electrons(adu, scene), truth, params, window, frame)
