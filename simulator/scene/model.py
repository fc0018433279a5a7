"""The typed, frozen :class:`Scene`: every table of a scene file, validated."""
from __future__ import annotations

import hashlib
import json
from typing import Any

from .bench import Ambient, Detector, Laser, Meta, PhysicalPsf, Psf, Receiver, Sequence, Wedge
from .effects import Aberrations, Background, Ghosts, Jitter, Noise, Stop, Vibration
from .fields import Table

__all__ = ["Scene", "EFFECT_TABLES"]

#: Opt-in tables: absent means the effect is off.
EFFECT_TABLES = ("aberrations", "noise", "background", "jitter", "vibration", "ghosts", "stop", "detector.adc",
                 "receiver.distortion")


class Scene(Table):
    """A whole bench: the tables of a scene file, each typed and validated (see ``docs/bench.md``).

    Required tables: ``scene``, ``laser``, ``wedge`` (with ``wedge.glass``), ``ambient``, ``receiver``,
    ``detector``, ``sequence``. ``psf`` defaults to ``{type = "physical"}``. The effects
    (:data:`EFFECT_TABLES`) are off unless declared.
    """

    scene: Meta
    laser: Laser
    wedge: Wedge
    ambient: Ambient
    receiver: Receiver
    detector: Detector
    sequence: Sequence
    psf: Psf = PhysicalPsf(type="physical")
    aberrations: Aberrations | None = None
    noise: Noise | None = None
    background: Background | None = None
    jitter: Jitter | None = None
    vibration: Vibration | None = None
    ghosts: Ghosts | None = None
    stop: Stop | None = None

    def canonical_json(self) -> str:
        """The resolved scene (defaults filled in) as canonical JSON: sorted keys, no spaces, float repr."""
        return json.dumps(self.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))

    @property
    def scene_hash(self) -> str:
        """sha256 hex digest of :meth:`canonical_json`: equal for equal physics, whatever the file's layout."""
        return hashlib.sha256(self.canonical_json().encode()).hexdigest()

    def detector_noise_tables(self) -> dict[str, dict[str, Any]]:
        """The declared detector stages as tables for ``DetectorNoise.from_tables`` (fixed order there).

        ``background -> level_e``, ``noise.shot``, ``detector.adc.full_well_e -> full_well.capacity_e``,
        ``noise.read -> read.sigma_e``, ``detector.adc.gain_e_per_adu/offset_adu -> gain``,
        ``detector.adc.bit_depth -> adc.bits``.
        """
        tables: dict[str, dict[str, Any]] = {}
        if self.background is not None:
            tables["background"] = {"level_e": self.background.level_e}
        if self.noise is not None and self.noise.shot is not None:
            tables["shot"] = {}
        adc = self.detector.adc
        if adc is not None:
            tables["full_well"] = {"capacity_e": adc.full_well_e}
        if self.noise is not None and self.noise.read is not None:
            tables["read"] = {"sigma_e": self.noise.read.sigma_e}
        if adc is not None:
            tables["gain"] = {"e_per_adu": adc.gain_e_per_adu, "offset_adu": adc.offset_adu}
            tables["adc"] = {"bits": adc.bit_depth}
        return tables

    def psf_sampling(self) -> tuple[float, float]:
        """``(pixels_per_lambda_f_over_d, w0_over_r)`` for the spot model.

        Physical: ``p = lambda f / (D pitch)`` and ``w0 / R = beam_radius_mm / (aperture_mm / 2)``;
        dimensionless: the values given in ``[psf]``.
        """
        if self.psf.type == "dimensionless":
            return self.psf.pixels_per_lambda_f_over_d, self.psf.w0_over_r
        lam_mm = self.laser.wavelength_nm * 1e-6
        p = lam_mm * self.receiver.focal_length_mm / (self.receiver.aperture_mm * self.detector.pitch_um * 1e-3)
        return p, self.laser.beam_radius_mm / (0.5 * self.receiver.aperture_mm)
