"""Typed, frozen settings of the spot detector and the expected layout a scene's trace predicts.

:class:`DetectionParams` holds the detector's knobs (threshold, matched filter, area, merge test,
saturation level); :class:`ExpectedLayout` the traced spots at zero tilt (positions and relative powers)
that tell main spots from ghosts and front from rear. :func:`params_from_scene` derives both from a scene.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from .. import validate

__all__ = ["DetectionParams", "ExpectedLayout", "ExpectedSpot", "params_from_scene", "saturation_of_scene",
           "DEFAULT_GHOST_FLUX_RATIO"]

#: Without a traced layout, a spot fainter than this fraction of the brightest spot's flux is a ghost.
DEFAULT_GHOST_FLUX_RATIO = 0.1


@dataclass(frozen=True)
class ExpectedSpot:
    """One traced spot: path label, paraxial position ``(x, y)`` in frame px (float64), relative power."""

    path: str
    x_px: float
    y_px: float
    relative_power: float


@dataclass(frozen=True)
class ExpectedLayout:
    """The spots a scene's trace predicts (zero beam tilt): ``front``, ``rear``, then ghosts by order.

    Only the relative geometry is used to assign paths: jitter and drift move every spot together, so
    the front-to-rear vector is nearly invariant while the absolute positions wander by pixels.
    """

    spots: tuple[ExpectedSpot, ...]

    def __post_init__(self) -> None:
        paths = [s.path for s in self.spots]
        if "front" not in paths or "rear" not in paths:
            raise validate.fail("layout.spots paths", "a list holding 'front' and 'rear'", paths)

    def spot(self, path: str) -> ExpectedSpot:
        """The expected spot of ``path``."""
        for s in self.spots:
            if s.path == path:
                return s
        raise KeyError(f"no expected spot {path!r}; layout has {[s.path for s in self.spots]}")

    @property
    def ghosts(self) -> tuple[ExpectedSpot, ...]:
        """Expected ghost spots (every path other than front and rear)."""
        return tuple(s for s in self.spots if s.path not in ("front", "rear"))

    @property
    def ghost_flux_ratio(self) -> float:
        """Flux ratio (to the brightest main spot) that separates main spots from ghosts.

        The geometric mean of the weakest main spot's ratio and the brightest ghost's ratio (both relative
        to the brightest main spot); with no traced ghost, :data:`DEFAULT_GHOST_FLUX_RATIO` times the
        weakest main ratio. For the wedge benches: mains 1 and 0.93, ghost2 1.1e-3, so the cut is 0.032.
        """
        mains = [self.spot("front").relative_power, self.spot("rear").relative_power]
        top = max(mains)
        if top <= 0.0:
            return DEFAULT_GHOST_FLUX_RATIO
        weakest_main = min(mains) / top
        ghosts = [g.relative_power / top for g in self.ghosts if g.relative_power > 0.0]
        if not ghosts:
            return DEFAULT_GHOST_FLUX_RATIO * weakest_main
        return math.sqrt(weakest_main * min(max(ghosts), weakest_main))


@dataclass(frozen=True)
class DetectionParams:
    """Settings of :func:`simulator.detection.detect_spots`. Levels are in the frame's unit (ADU or e-).

    Attributes
    ----------
    k_sigma : float
        Threshold of the matched-filtered, background-subtracted frame in units of its noise sigma, in
        [1, 1000]. 5 keeps a 2048 x 2048 noise frame free of false detections.
    smoothing_sigma_px : float
        Standard deviation of the Gaussian matched filter in px, in [0.3, 20]; about the spot core's
        Gaussian sigma (``p / (pi w0/R)`` for the unaberrated spot, 0.95 px for the bench's sampling).
    min_area_px : int
        Components of fewer above-threshold pixels are rejected, in [1, 10000].
    background_stride : int
        The background and noise come from the median and MAD of every ``stride``-th pixel per axis, in
        [1, 64] (8: 65536 samples of a 2048 x 2048 frame, sigma to about 0.5 %).
    relative_floor : float
        The threshold is at least this fraction of the filtered frame's maximum, in [0, 1): it matters
        only for (nearly) noise-free frames, where the MAD is 0.
    merge_peak_fraction : float
        A second local maximum of the filtered frame inside one component, at least this fraction of the
        component's highest one, in (0, 1] ...
    merge_dip_fraction : float
        ... with a dip between them below this fraction of the second maximum, in (0, 1], marks the
        component as two merged spots (``merged = True``).
    merge_min_separation_px : float
        Maxima closer than this (px) count as one, in [1, 100].
    saturation_level : float or None
        A pixel at or above ``saturation_level - saturation_margin`` counts as saturated; ``None``: the
        frame has no saturation level (no ADC and no full well).
    saturation_margin : float
        See ``saturation_level``, >= 0 (3 read-noise sigmas when the full well, not the ADC, saturates).
    ghost_flux_ratio : float or None
        Main/ghost cut on the flux relative to the brightest spot, in (0, 1); ``None``: the layout's
        :attr:`ExpectedLayout.ghost_flux_ratio`, or :data:`DEFAULT_GHOST_FLUX_RATIO` without a layout.
    layout : ExpectedLayout or None
        Traced spots for the front/rear assignment; ``None``: the brighter main spot is ``front``.
    ghost_match_radius_px : float
        A ghost gets the path of the nearest expected ghost within this distance (after shifting the
        layout onto the detected main spots), in (0, 1e4]; otherwise its path is ``None``.
    """

    k_sigma: float = 5.0
    smoothing_sigma_px: float = 1.0
    min_area_px: int = 5
    background_stride: int = 8
    relative_floor: float = 1e-5
    merge_peak_fraction: float = 0.2
    merge_dip_fraction: float = 0.8
    merge_min_separation_px: float = 3.0
    saturation_level: float | None = None
    saturation_margin: float = 0.0
    ghost_flux_ratio: float | None = None
    layout: ExpectedLayout | None = field(default=None)
    ghost_match_radius_px: float = 8.0

    def __post_init__(self) -> None:
        validate.number("k_sigma", self.k_sigma, 1.0, 1000.0)
        validate.number("smoothing_sigma_px", self.smoothing_sigma_px, 0.3, 20.0)
        validate.integer("min_area_px", self.min_area_px, 1, 10000)
        validate.integer("background_stride", self.background_stride, 1, 64)
        validate.number("relative_floor", self.relative_floor, 0.0, 0.999999)
        validate.number("merge_peak_fraction", self.merge_peak_fraction, 0.0, 1.0, low_open=True)
        validate.number("merge_dip_fraction", self.merge_dip_fraction, 0.0, 1.0, low_open=True)
        validate.number("merge_min_separation_px", self.merge_min_separation_px, 1.0, 100.0)
        if self.saturation_level is not None:
            validate.number("saturation_level", self.saturation_level)
        validate.number("saturation_margin", self.saturation_margin, 0.0, 1e300)
        if self.ghost_flux_ratio is not None:
            validate.number("ghost_flux_ratio", self.ghost_flux_ratio, 0.0, 0.999999, low_open=True)
        validate.instance("layout", self.layout, ExpectedLayout, optional=True)
        validate.number("ghost_match_radius_px", self.ghost_match_radius_px, 0.0, 1e4, low_open=True)

    @property
    def main_ghost_ratio(self) -> float:
        """The main/ghost flux cut in use (see ``ghost_flux_ratio``)."""
        if self.ghost_flux_ratio is not None:
            return self.ghost_flux_ratio
        if self.layout is not None:
            return self.layout.ghost_flux_ratio
        return DEFAULT_GHOST_FLUX_RATIO


def saturation_of_scene(scene, unit: str) -> tuple[float | None, float]:
    """``(saturation_level, saturation_margin)`` of a scene's frames in ``unit`` (``"adu"`` or ``"e"``).

    With ``[detector.adc]``: the lower of the ADC's top code ``2**bits - 1`` (exact codes, margin 0) and
    the full well ``full_well_e / gain + offset`` (read noise is added after the full well, so the margin
    is 3 read-noise sigmas); in e- the same level converted by :func:`simulator.detection.adu_to_electrons`.
    Without it there is no saturation: ``(None, 0.0)``.
    """
    if unit not in ("adu", "e"):
        raise ValueError(f"unit must be 'adu' or 'e'; got {unit!r}")
    adc = scene.detector.adc
    if adc is None:
        return None, 0.0
    gain, offset = adc.gain_e_per_adu, adc.offset_adu
    top_code = float(2**adc.bit_depth - 1)
    full_well_adu = adc.full_well_e / gain + offset
    read = scene.noise.read.sigma_e if scene.noise is not None and scene.noise.read is not None else 0.0
    if top_code <= full_well_adu:
        level, margin = top_code, 0.0
    else:
        level, margin = full_well_adu, 3.0 * read / gain
    if unit == "e":
        return (level - offset) * gain, margin * gain
    return level, margin


def params_from_scene(scene, unit: str | None = None, **overrides) -> DetectionParams:
    """Detection settings for frames of ``scene``: traced layout, matched filter and saturation.

    Parameters
    ----------
    scene : simulator.scene.Scene
        The bench; it is traced once at zero tilt (front, rear and the declared ghosts).
    unit : {"adu", "e"} or None
        Unit of the frames; ``None``: the renderer's, ADU when the scene declares ``[detector.adc]``,
        otherwise photo-electrons.
    **overrides
        Any other :class:`DetectionParams` field.

    Notes
    -----
    ``smoothing_sigma_px`` defaults to the unaberrated spot's Gaussian sigma ``p / (pi w0/R)`` (half its
    1/e^2 radius), at least 0.5 px.
    """
    from ..geometry import trace

    if unit is None:
        unit = "adu" if scene.detector.adc is not None else "e"
    result = trace(scene)
    layout = ExpectedLayout(tuple(ExpectedSpot(s.path, s.x_px, s.y_px, s.relative_power) for s in result.spots))
    p, w0_over_r = scene.psf_sampling()
    level, margin = saturation_of_scene(scene, unit)
    settings = {
        "smoothing_sigma_px": min(20.0, max(0.5, p / (math.pi * w0_over_r))),
        "saturation_level": level,
        "saturation_margin": margin,
        "layout": layout,
    }
    settings.update(overrides)
    return DetectionParams(**settings)
