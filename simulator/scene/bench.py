"""The bench tables of a scene: laser, wedge and glass, ambient medium, receiver, detector, sequence, PSF.

Lab frame (right-handed, mm): the wedge's front face is the plane ``z = 0`` with outward normal ``+z``;
the glass lies at ``z < 0``. The plane of incidence is the ``x-z`` plane: the nominal beam travels along
``(-sin(theta), 0, -cos(theta))`` and its front reflection along ``(-sin(theta), 0, cos(theta))``.
See ``docs/bench.md`` for the receiver frame and the detector's optical axis.
"""
from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import Field, field_validator

from .fields import Table, integer, number

__all__ = [
    "Meta", "LinearPolarisation", "Unpolarised", "Laser", "DirectIndex", "SellmeierIndex", "Wedge",
    "Vacuum", "Air", "AmbientIndex", "RadialDistortion", "Receiver", "Adc", "Detector", "Sequence",
    "PhysicalPsf", "DimensionlessPsf", "MALITSON_B", "MALITSON_C_UM", "AIR_INDEX",
]

#: Malitson (1965) fused silica, ``n^2 - 1 = sum_i B_i lambda^2 / (lambda^2 - C_i^2)``, lambda in um.
MALITSON_B = (0.6961663, 0.4079426, 0.8974794)
MALITSON_C_UM = (0.0684043, 0.1162414, 9.896161)
#: Mitsuba's default exterior index for its dielectric ("air"); stated here so a scene chooses it openly.
AIR_INDEX = 1.000277


class Meta(Table):
    """``[scene]``: a name and a free description; neither changes the physics (both enter the hash)."""

    name: str
    description: str = ""


class LinearPolarisation(Table):
    """Linear polarisation at ``angle_deg`` from s (E along lab ``y``) towards p; 0 is s, 90 is p."""

    type: Literal["linear"]
    angle_deg: number(-180.0, 180.0) = 0.0


class Unpolarised(Table):
    """Unpolarised light: every power is the mean of the s and p powers (incoherent sum)."""

    type: Literal["unpolarised"]


Polarisation = Annotated[Union[LinearPolarisation, Unpolarised], Field(discriminator="type")]
_POLARISATION_SHORTHAND = {
    "s": {"type": "linear", "angle_deg": 0.0},
    "p": {"type": "linear", "angle_deg": 90.0},
    "unpolarised": {"type": "unpolarised"},
}


class Laser(Table):
    """``[laser]``: the incident beam.

    Attributes
    ----------
    wavelength_nm : float
        Vacuum wavelength, in [200, 20000] nm.
    beam_radius_mm : float
        1/e^2 intensity radius ``w0`` of the Gaussian beam at the receiver's pupil, in (0, 1000] mm.
    incidence_deg : float
        Angle of incidence on the front face in the ``x-z`` plane, in [0, 80] deg.
    signal_e : float
        Photo-electrons per frame that the whole incident beam would give; a spot gets this times its
        relative power. In [0, 1e15].
    polarisation
        ``{type = "linear", angle_deg}`` or ``{type = "unpolarised"}``; the strings ``"s"``, ``"p"``,
        ``"unpolarised"`` are shorthands.
    """

    wavelength_nm: number(200.0, 20000.0)
    beam_radius_mm: number(0.0, 1000.0, lo_open=True)
    incidence_deg: number(0.0, 80.0) = 0.0
    signal_e: number(0.0, 1e15) = 1.0e6
    polarisation: Polarisation = LinearPolarisation(type="linear")

    @field_validator("polarisation", mode="before")
    @classmethod
    def _shorthand(cls, value: Any) -> Any:
        if isinstance(value, str):
            if value not in _POLARISATION_SHORTHAND:
                raise ValueError(
                    f"must be a table or one of {', '.join(_POLARISATION_SHORTHAND)}; got {value!r}"
                )
            return _POLARISATION_SHORTHAND[value]
        return value


class DirectIndex(Table):
    """Glass index given directly (e.g. the paper's 1.458464 for fused silica at 1064.4 nm)."""

    type: Literal["index"]
    index: number(1.0, 5.0)


class SellmeierIndex(Table):
    """Glass index from a three-term Sellmeier model at the laser wavelength (default: Malitson silica)."""

    type: Literal["sellmeier"]
    b: tuple[number(0.0, 100.0), number(0.0, 100.0), number(0.0, 100.0)] = MALITSON_B
    c_um: tuple[number(0.0, 1000.0), number(0.0, 1000.0), number(0.0, 1000.0)] = MALITSON_C_UM


Glass = Annotated[Union[DirectIndex, SellmeierIndex], Field(discriminator="type")]


class Wedge(Table):
    """``[wedge]``: a round fused-silica wedge, front face at ``z = 0``.

    Attributes
    ----------
    angle_urad : float
        Wedge angle between the faces, in (0, 0.1] rad expressed in microradians: (0, 1e5].
    tilt_azimuth_deg : float
        Direction, in the front face and measured from the plane of incidence (lab ``+x``) towards
        ``+y``, in which the glass gets thicker; 0 or 180 is an in-plane wedge, 90 out of plane. [-360, 360].
    thickness_mm : float
        Thickness on the axis ``x = y = 0``, in (0, 1000] mm.
    diameter_mm : float
        Diameter of both faces, in (0, 2000] mm.
    glass
        ``[wedge.glass]``: ``{type = "index", index}`` or ``{type = "sellmeier", b, c_um}``.
    """

    angle_urad: number(0.0, 1.0e5, lo_open=True)
    tilt_azimuth_deg: number(-360.0, 360.0) = 0.0
    thickness_mm: number(0.0, 1000.0, lo_open=True) = 10.0
    diameter_mm: number(0.0, 2000.0, lo_open=True) = 50.8
    glass: Glass


class Vacuum(Table):
    """Ambient index exactly 1."""

    type: Literal["vacuum"]


class Air(Table):
    """Ambient air with Mitsuba's dielectric default, 1.000277."""

    type: Literal["air"]


class AmbientIndex(Table):
    """Ambient index given directly."""

    type: Literal["index"]
    index: number(1.0, 3.0)


Ambient = Annotated[Union[Vacuum, Air, AmbientIndex], Field(discriminator="type")]


class RadialDistortion(Table):
    """Receiver distortion of the paraxial positions: ``r' = r (1 + k1 r^2 + k2 r^4)``, r in focal-plane mm.

    This moves the truth itself; a wavefront tilt ``W311`` in ``[aberrations]`` instead moves the rendered
    spot away from its paraxial point. Declare one or the other for the same physics.
    """

    type: Literal["radial"]
    k1_per_mm2: number(-1.0, 1.0) = 0.0
    k2_per_mm4: number(-1.0, 1.0) = 0.0


class Receiver(Table):
    """``[receiver]``: the telescope that focuses the reflected beams on the detector.

    Attributes
    ----------
    aperture_mm : float
        Clear aperture (entrance-pupil diameter) ``D``, in (0, 10000] mm.
    focal_length_mm : float
        Effective focal length ``f``, in (0, 1e6] mm.
    distance_mm : float
        Distance from the front face's centre to the entrance pupil along the receiver axis, [100, 1e6] mm.
    axis_offset_x_urad, axis_offset_y_urad : float
        Rotation of the receiver axis away from the nominal front reflection, towards the detector's
        ``+x`` (in the plane of incidence) and ``+y``; the front spot then lands at about
        ``centre - f * offset / pitch``. [-0.2, 0.2] rad expressed in microradians.
    full_field_mm : float or None
        Focal-plane radius of the full field (field height ``h = 1``); default: the detector's half-diagonal.
    distortion
        Optional ``[receiver.distortion]`` (``type = "radial"``).
    """

    aperture_mm: number(0.0, 1.0e4, lo_open=True)
    focal_length_mm: number(0.0, 1.0e6, lo_open=True)
    distance_mm: number(100.0, 1.0e6) = 3000.0
    axis_offset_x_urad: number(-2.0e5, 2.0e5) = 0.0
    axis_offset_y_urad: number(-2.0e5, 2.0e5) = 0.0
    full_field_mm: number(0.0, 1.0e4, lo_open=True) | None = None
    distortion: RadialDistortion | None = None


class Adc(Table):
    """``[detector.adc]``: saturation, conversion gain and quantisation.

    Maps onto :mod:`simulator.detector.stages`: ``full_well`` (``capacity_e = full_well_e``), ``gain``
    (``e_per_adu = gain_e_per_adu``, ``offset_adu``) and ``adc`` (``bits = bit_depth``).
    """

    bit_depth: integer(1, 24)
    full_well_e: number(0.0, 1e15, lo_open=True)
    gain_e_per_adu: number(0.0, 1e6, lo_open=True)
    offset_adu: number(0.0, 2.0**24) = 0.0


class Detector(Table):
    """``[detector]``: a pixel array; pixel centres at integers, the receiver axis at its centre."""

    width_px: integer(8, 65536)
    height_px: integer(8, 65536)
    pitch_um: number(0.0, 1000.0, lo_open=True)
    frame_rate_hz: number(0.0, 1.0e6, lo_open=True)
    adc: Adc | None = None


class Sequence(Table):
    """``[sequence]``: the number of frames of a campaign and the seed all its randomness derives from."""

    frames: integer(1, 10**8)
    seed: integer(0, 2**63 - 1)


class PhysicalPsf(Table):
    """PSF sampling from the physics: ``p = lambda f / (D pitch)``, ``w0 / R`` from the beam and aperture."""

    type: Literal["physical"]
    window_px: integer(4, 512) = 32


class DimensionlessPsf(Table):
    """PSF sampling given directly (the documented footprint choice shared with the synthetic data set)."""

    type: Literal["dimensionless"]
    pixels_per_lambda_f_over_d: number(0.05, 100.0, lo_open=True)
    w0_over_r: number(0.01, 100.0, lo_open=True)
    window_px: integer(4, 512) = 32


Psf = Annotated[Union[PhysicalPsf, DimensionlessPsf], Field(discriminator="type")]
