"""Opt-in effect tables: a scene without a table has the effect off (it costs nothing, changes no pixel).

Each table carries a ``type``; where only one variant exists the type has a default and may be omitted.
Angles of the beam and the wedge are small rotations in microradians about two axes: ``x`` tilts in the
plane of incidence (moves spots along the detector's ``x``), ``y`` out of it (along ``y``).
"""
from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import Field

from .fields import Table, integer, number, seidel_vector

__all__ = [
    "FieldSeidel", "StaticSeidel", "ShotNoise", "ReadNoise", "Noise", "Background", "Jitter",
    "SinusoidVibration", "GaussianVibration", "Ghosts", "Stop",
]

_RAD = number(-100.0, 100.0)


class FieldSeidel(Table):
    """``[aberrations] type = "field_seidel"``: the receiver's Seidel aberrations with field dependence.

    Classic wave-aberration coefficients in radians at the pupil edge (``rho = 1``) and the full field
    (``h = 1``, see ``receiver.full_field_mm``)::

        W = W040 rho^4 + W131 h rho^3 cos(t) + W222 h^2 rho^2 cos^2(t) + W220 h^2 rho^2 + W311 h^3 rho cos(t)

    with ``t`` from the spot's meridional direction. In the spot model's basis (``rho^2 cos(2t)`` for
    astigmatism) a spot at field height ``h`` gets ``S1 = W040``, ``S2 = W131 h``, ``S3 = W222 h^2 / 2``,
    ``S4 = (W220 + W222 / 2) h^2``, ``S5 = W311 h^3``, rendered with the aberration frame rotated to the
    spot's field azimuth.
    """

    type: Literal["field_seidel"]
    w040_rad: _RAD = 0.0
    w131_rad: _RAD = 0.0
    w222_rad: _RAD = 0.0
    w220_rad: _RAD = 0.0
    w311_rad: _RAD = 0.0


class StaticSeidel(Table):
    """``[aberrations] type = "static"``: measured Seidel vectors per spot, in the detector frame (t = 0 on +x).

    ``ghost_rad`` applies to every ghost; when absent the ghosts carry ``rear_rad``.
    """

    type: Literal["static"]
    front_rad: seidel_vector
    rear_rad: seidel_vector
    ghost_rad: seidel_vector | None = None


Aberrations = Annotated[Union[FieldSeidel, StaticSeidel], Field(discriminator="type")]


class ShotNoise(Table):
    """``[noise.shot]``: Poisson shot noise on signal + background (stage ``shot``)."""

    type: Literal["poisson"] = "poisson"


class ReadNoise(Table):
    """``[noise.read]``: Gaussian read noise of ``sigma_e`` e- rms (stage ``read``)."""

    type: Literal["gaussian"] = "gaussian"
    sigma_e: number(0.0, 1.0e6)


class Noise(Table):
    """``[noise]``: holds only the declared noise stages."""

    shot: ShotNoise | None = None
    read: ReadNoise | None = None


class Background(Table):
    """``[background]``: uniform expected background, ``level_e`` photo-electrons per pixel per frame."""

    type: Literal["uniform"] = "uniform"
    level_e: number(0.0, 1.0e15)


class Jitter(Table):
    """``[jitter]``: pointing jitter of the incoming beam, moving both spots together.

    Per frame ``i`` at time ``t = i / frame_rate_hz`` the beam tilt is
    ``drift * t + N(0, sigma^2)`` per axis, in microradians, drawn from frame ``i``'s own generator.
    """

    type: Literal["gaussian"] = "gaussian"
    sigma_x_urad: number(0.0, 1.0e4) = 0.0
    sigma_y_urad: number(0.0, 1.0e4) = 0.0
    drift_x_urad_per_s: number(-1.0e3, 1.0e3) = 0.0
    drift_y_urad_per_s: number(-1.0e3, 1.0e3) = 0.0


class SinusoidVibration(Table):
    """``[vibration] type = "sinusoid"``: tilt ``A sin(2 pi f t + phase)`` of the wedge or the receiver."""

    type: Literal["sinusoid"]
    target: Literal["wedge", "receiver"] = "wedge"
    amplitude_x_urad: number(0.0, 1.0e4) = 0.0
    amplitude_y_urad: number(0.0, 1.0e4) = 0.0
    frequency_hz: number(0.0, 1.0e6)
    phase_deg: number(-360.0, 360.0) = 0.0


class GaussianVibration(Table):
    """``[vibration] type = "gaussian"``: independent random tilt per frame of the wedge or the receiver."""

    type: Literal["gaussian"]
    target: Literal["wedge", "receiver"] = "wedge"
    sigma_x_urad: number(0.0, 1.0e4) = 0.0
    sigma_y_urad: number(0.0, 1.0e4) = 0.0


Vibration = Annotated[Union[SinusoidVibration, GaussianVibration], Field(discriminator="type")]


class Ghosts(Table):
    """``[ghosts]``: internal multiple reflections up to ``max_order`` rear-face reflections.

    Order 1 is the main rear spot; order ``k >= 2`` is labelled ``ghost{k}`` (``k`` rear and ``k - 1``
    internal front reflections). Ghosts below ``min_relative_power`` are not reported.
    """

    type: Literal["internal"] = "internal"
    max_order: integer(2, 20) = 2
    min_relative_power: number(0.0, 1.0) = 0.0


class Stop(Table):
    """``[stop]``: a hard circular aperture stop at the pupil edge ``rho = 1`` (truncates the beam)."""

    type: Literal["circular"] = "circular"
