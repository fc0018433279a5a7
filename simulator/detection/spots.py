"""Find the spots of a full frame with OpenCV: background, matched filter, threshold, components.

Steps of :func:`detect_spots` (see ``docs/detection.md``):

1. background level ``b`` and pixel noise ``sigma``: median and ``1.4826 MAD`` of a regular subsample;
2. matched filter: ``cv2.GaussianBlur`` of ``frame - b`` (float32, see below) with a Gaussian of the
   spot core's width; its noise is ``sigma * sum(g^2)^(1/2)`` for the normalised kernel ``g``;
3. threshold at ``k_sigma`` times that noise (and at least ``relative_floor`` of the filtered maximum);
4. ``cv2.connectedComponents`` (8-connected), statistics from the sparse above-threshold pixels;
   components under ``min_area_px`` are dropped;
5. per component, in float64 on the unfiltered frame: flux ``sum(frame - b)`` and the coarse position
   (centre of gravity of ``frame - b``) over its pixels, peak, saturated pixels, and the merge test
   (two maxima of the filtered frame with a dip between them);
6. rank by flux, label ``main``/``ghost`` and assign paths (:mod:`.labels`), and place each spot's
   estimator window inside the frame (:func:`.windows.window_origins`).

The filter runs in float32: it only decides which pixels belong to a spot (a threshold decision at
``k_sigma`` noise sigmas, where float32's 6e-8 relative rounding is immaterial); every flux and position
is then summed in float64 from the original frame.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .background import check_frame, median_mad
from .config import DetectionParams, params_from_scene
from .labels import assign_labels
from .windows import cut_windows, window_origins

__all__ = ["DetectedSpot", "Detection", "detect_spots"]


@dataclass(frozen=True)
class DetectedSpot:
    """One detected spot.

    Attributes
    ----------
    x_px, y_px : float
        Coarse position in frame px (float64): centre of gravity of the background-subtracted frame over
        the component's pixels; x = column, y = row, pixel centres at integers.
    flux : float
        Background-subtracted sum over the component, in the frame's unit (ADU or e-).
    peak : float
        Highest raw pixel of the component (background included), in the frame's unit.
    area_px : int
        Pixels of the component above the threshold of the filtered frame.
    label : str
        ``"main"`` or ``"ghost"`` (see :mod:`.labels`).
    path : str or None
        ``"front"``, ``"rear"`` for main spots; ``"ghost{k}"`` for a ghost matched to the traced layout,
        else ``None``.
    window_origin : (int, int)
        Frame ``(x, y)`` of pixel ``[0, 0]`` of the spot's estimator window (inside the frame).
    edge_clipped : bool
        The centred window would have left the frame: it was shifted inside, off-centre.
    saturated_px : int
        Component pixels at or above the saturation level (0 when the frame has none).
    merged : bool
        The component holds two maxima with a dip between them: spots too close to separate.
    neighbour_in_window : bool
        Another detected spot's position lies inside this spot's window.
    """

    x_px: float
    y_px: float
    flux: float
    peak: float
    area_px: int
    label: str
    path: str | None
    window_origin: tuple[int, int]
    edge_clipped: bool
    saturated_px: int
    merged: bool
    neighbour_in_window: bool

    @property
    def saturated(self) -> bool:
        """At least one saturated pixel."""
        return self.saturated_px > 0


@dataclass(frozen=True)
class Detection:
    """Spots of one frame, sorted by decreasing flux, and the statistics the detector used.

    Attributes
    ----------
    spots : tuple of DetectedSpot
        Sorted by decreasing flux; empty when nothing passed the threshold.
    background, noise_sigma : float
        Background level and pixel-noise sigma (median, 1.4826 MAD), frame unit.
    threshold : float
        Threshold applied to the matched-filtered frame, frame unit.
    window : int
        Estimator window side the origins were placed for, px.
    frame_shape : (int, int)
        ``(rows, cols)`` of the frame.
    """

    spots: tuple[DetectedSpot, ...]
    background: float
    noise_sigma: float
    threshold: float
    window: int
    frame_shape: tuple[int, int]

    def __len__(self) -> int:
        return len(self.spots)

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) float64 coarse positions ``(x, y)`` in frame px, flux order."""
        return np.array([[s.x_px, s.y_px] for s in self.spots], dtype=np.float64).reshape(-1, 2)

    @property
    def origins(self) -> np.ndarray:
        """(N, 2) int64 window origins ``(x, y)``, flux order."""
        return np.array([s.window_origin for s in self.spots], dtype=np.int64).reshape(-1, 2)

    @property
    def main(self) -> tuple[DetectedSpot, ...]:
        """The main spots (at most two), flux order."""
        return tuple(s for s in self.spots if s.label == "main")

    @property
    def ghosts(self) -> tuple[DetectedSpot, ...]:
        """Every spot labelled ghost, flux order."""
        return tuple(s for s in self.spots if s.label == "ghost")

    @property
    def has_pair(self) -> bool:
        """Both a front and a rear spot were found, neither merged."""
        paths = {s.path: s for s in self.main}
        return "front" in paths and "rear" in paths and not any(s.merged for s in self.main)

    def spot(self, path: str) -> DetectedSpot:
        """The detected spot of ``path`` (``"front"``, ``"rear"``, ``"ghost2"`` ...)."""
        for s in self.spots:
            if s.path == path:
                return s
        raise KeyError(f"no detected spot {path!r}; detected paths: {[s.path for s in self.spots]}")

    def windows(self, frame, spots: tuple[DetectedSpot, ...] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Cut the estimator windows of ``spots`` (default all) from ``frame``: ``(windows, origins)``.

        Same as :func:`simulator.detection.cut_windows` at the spots' positions with this detection's
        window size: float64 ``(B, window, window)`` copies and int64 ``(B, 2)`` origins.
        """
        chosen = self.spots if spots is None else tuple(spots)
        centres = np.array([[s.x_px, s.y_px] for s in chosen], dtype=np.float64).reshape(-1, 2)
        if centres.shape[0] == 0:
            return np.empty((0, self.window, self.window)), np.empty((0, 2), dtype=np.int64)
        return cut_windows(frame, centres, self.window)


def _resolve_params(scene_or_params, unit: str | None) -> DetectionParams:
    if scene_or_params is None:
        return DetectionParams()
    if isinstance(scene_or_params, DetectionParams):
        return scene_or_params
    from ..scene import Scene

    if isinstance(scene_or_params, Scene):
        return params_from_scene(scene_or_params, unit)
    raise ValueError("scene_or_params must be a Scene, a DetectionParams or None; got "
                     f"{type(scene_or_params).__name__}")


def _components(mask: np.ndarray, labels: np.ndarray, count: int, min_area: int):
    """Yield ``(rows, cols)`` int64 pixel indices of each labelled component with at least ``min_area`` pixels.

    The statistics come from the sparse above-threshold pixels (``cv2.findNonZero``): on a 2048 x 2048
    frame ``cv2.connectedComponentsWithStats`` spends about six times the labelling's time on its
    full-frame statistics pass, while a frame holds only a few hundred spot pixels.
    """
    points = cv2.findNonZero(mask)
    if points is None or count < 2:
        return
    points = np.asarray(points).reshape(-1, 2)
    cols = points[:, 0].astype(np.int64)
    rows = points[:, 1].astype(np.int64)
    ids = labels[rows, cols]
    order = np.argsort(ids, kind="stable")
    ids, rows, cols = ids[order], rows[order], cols[order]
    starts = np.searchsorted(ids, np.arange(1, count + 1))
    for i in range(count - 1):
        lo, hi = starts[i], starts[i + 1]
        if hi - lo >= min_area:
            yield rows[lo:hi], cols[lo:hi]


def _merged(smooth: np.ndarray, mask: np.ndarray, params: DetectionParams) -> bool:
    """Two maxima of ``smooth`` inside ``mask`` with a dip below ``merge_dip_fraction`` of the lower one."""
    local_max = cv2.dilate(smooth, np.ones((3, 3), np.uint8))
    rows, cols = np.nonzero((smooth >= local_max) & mask)
    if rows.size < 2:
        return False
    values = smooth[rows, cols].astype(np.float64)
    order = np.argsort(values)[::-1][:32]
    r0, c0, v0 = rows[order[0]], cols[order[0]], values[order[0]]
    for k in order[1:]:
        v = values[k]
        if v < params.merge_peak_fraction * v0:
            break
        dist = math.hypot(rows[k] - r0, cols[k] - c0)
        if dist < params.merge_min_separation_px:
            continue
        t = np.linspace(0.0, 1.0, int(math.ceil(2.0 * dist)) + 1)
        line = smooth[np.rint(r0 + t * (rows[k] - r0)).astype(int), np.rint(c0 + t * (cols[k] - c0)).astype(int)]
        if float(line.min()) < params.merge_dip_fraction * v:
            return True
    return False


def detect_spots(frame, scene_or_params=None, window: int = 32, *, unit: str | None = None) -> Detection:
    """Detect the spots of a full frame, rank them by flux, label main/ghost and front/rear.

    Parameters
    ----------
    frame : array_like, shape (H, W)
        Image indexed ``[row, col]`` (e.g. ``read_frame(path)[0]``), in ADU or e-; finite.
    scene_or_params : Scene, DetectionParams or None
        A scene gives :func:`params_from_scene` (traced layout, ghost cut, matched filter, saturation);
        ``None`` the defaults of :class:`DetectionParams`.
    window : int
        Estimator window side in px (32), at most ``min(H, W)``; sets each spot's window origin.
    unit : {"adu", "e"} or None
        Unit of ``frame`` when ``scene_or_params`` is a scene (for its saturation level); ``None``: the
        renderer's unit for that scene (ADU with ``[detector.adc]``, else e-).

    Returns
    -------
    Detection
        Spots sorted by decreasing flux; empty (no exception) when nothing passes the threshold.

    Raises
    ------
    ValueError
        Naming ``frame`` when it is not a finite 2-D real image; naming ``window`` when it does not fit.
    """
    array = check_frame(frame)
    params = _resolve_params(scene_or_params, unit)
    rows, cols = array.shape
    window_origins(np.zeros((0, 2)), window, (rows, cols))
    level, sigma = median_mad(array, params.background_stride)
    residual = np.asarray(array, dtype=np.float32) - np.float32(level)
    s = params.smoothing_sigma_px
    ksize = 2 * int(math.ceil(3.0 * s)) + 1
    kernel = cv2.getGaussianKernel(ksize, s, cv2.CV_64F).ravel()
    smooth = cv2.GaussianBlur(residual, (ksize, ksize), s, sigmaY=s, borderType=cv2.BORDER_REPLICATE)
    sigma_smooth = sigma * float(np.sum(kernel**2))
    top = float(smooth.max())
    threshold = max(params.k_sigma * sigma_smooth, params.relative_floor * max(top, 0.0))
    empty = Detection((), level, sigma, threshold, int(window), (rows, cols))
    if top <= threshold:
        return empty
    mask = (smooth > threshold).astype(np.uint8)
    count, labels = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_32S)
    found = []
    for member_rows, member_cols in _components(mask, labels, count, params.min_area_px):
        raw = np.asarray(array[member_rows, member_cols], dtype=np.float64)
        weights = raw - level
        flux = float(weights.sum())
        if not flux > 0.0:
            continue
        x = float(np.dot(weights, member_cols) / flux)
        y = float(np.dot(weights, member_rows) / flux)
        saturated = 0
        if params.saturation_level is not None:
            saturated = int(np.count_nonzero(raw >= params.saturation_level - params.saturation_margin))
        r0, c0 = int(member_rows.min()), int(member_cols.min())
        box = (slice(r0, int(member_rows.max()) + 1), slice(c0, int(member_cols.max()) + 1))
        member = np.zeros((box[0].stop - r0, box[1].stop - c0), dtype=bool)
        member[member_rows - r0, member_cols - c0] = True
        found.append((flux, x, y, float(raw.max()), int(member_rows.size), saturated,
                      _merged(smooth[box], member, params)))
    if not found:
        return empty
    found.sort(key=lambda f: -f[0])
    xy = np.array([[f[1], f[2]] for f in found], dtype=np.float64)
    flux = np.array([f[0] for f in found])
    labels_, paths = assign_labels(xy, flux, params)
    origins, clipped = window_origins(xy, window, (rows, cols))
    w = int(window)
    spots = []
    for k, f in enumerate(found):
        ox, oy = (int(v) for v in origins[k])
        inside = (xy[:, 0] >= ox - 0.5) & (xy[:, 0] < ox + w - 0.5) & (xy[:, 1] >= oy - 0.5) & (xy[:, 1] < oy + w - 0.5)
        inside[k] = False
        spots.append(DetectedSpot(
            x_px=f[1], y_px=f[2], flux=f[0], peak=f[3], area_px=f[4], label=labels_[k], path=paths[k],
            window_origin=(ox, oy), edge_clipped=bool(clipped[k]), saturated_px=f[5], merged=f[6],
            neighbour_in_window=bool(inside.any()),
        ))
    return Detection(tuple(spots), level, sigma, threshold, w, (rows, cols))
