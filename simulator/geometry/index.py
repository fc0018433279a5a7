"""Refractive indices of the wedge glass and the ambient medium, stated explicitly by the scene."""
from __future__ import annotations

import math

from ..scene.bench import AIR_INDEX, Air, AmbientIndex, DirectIndex, SellmeierIndex, Vacuum

__all__ = ["sellmeier_index", "glass_index", "ambient_index"]


def sellmeier_index(wavelength_nm: float, b: tuple[float, ...], c_um: tuple[float, ...]) -> float:
    """Three-term Sellmeier index ``sqrt(1 + sum_i b_i l^2 / (l^2 - c_i^2))``, ``l`` in um (float64).

    Parameters
    ----------
    wavelength_nm : float
        Wavelength in nm, > 0 and away from every resonance ``c_i``.
    b, c_um : tuple of float
        Oscillator strengths and resonance wavelengths in um (Malitson's fused silica by default in scenes).

    Raises
    ------
    ValueError
        If the wavelength sits on a resonance or the model gives ``n^2 <= 0`` there.
    """
    lam2 = (float(wavelength_nm) * 1e-3) ** 2
    if not lam2 > 0.0:
        raise ValueError(f"wavelength_nm must be > 0; got {wavelength_nm!r}")
    n2 = 1.0
    for bi, ci in zip(b, c_um, strict=True):
        denom = lam2 - ci * ci
        if abs(denom) < 1e-12:
            raise ValueError(f"wavelength_nm={wavelength_nm!r} sits on the Sellmeier resonance c_um={ci!r}")
        n2 += bi * lam2 / denom
    if n2 <= 0.0:
        raise ValueError(f"Sellmeier model gives n^2 = {n2!r} <= 0 at wavelength_nm={wavelength_nm!r}")
    return math.sqrt(n2)


def glass_index(glass: DirectIndex | SellmeierIndex, wavelength_nm: float) -> float:
    """The glass index of ``[wedge.glass]`` at ``wavelength_nm``: the given value or the Sellmeier model's."""
    if isinstance(glass, DirectIndex):
        return float(glass.index)
    return sellmeier_index(wavelength_nm, glass.b, glass.c_um)


def ambient_index(ambient: Vacuum | Air | AmbientIndex) -> float:
    """The ambient index of ``[ambient]``: vacuum 1, air 1.000277 (Mitsuba's default), or the given value."""
    if isinstance(ambient, Vacuum):
        return 1.0
    if isinstance(ambient, Air):
        return AIR_INDEX
    return float(ambient.index)
