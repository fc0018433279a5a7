"""Recalibration of a robust network's ``sigma_xy`` on held-out spots, keyed on what the window shows.

A network's Gaussian NLL head learns a sigma that is right on average over its training set but not in
every noise regime: the shipped ``net`` covers 0.64 of its per-axis errors at 20-25 dB on the paper's set
and 0.78 above 30 dB on the extended set, where a calibrated sigma covers 0.683. The calibration
multiplies each spot's sigma by a factor read from a table over two keys the estimator measures on the
window itself (never the truth):

- the border noise ``n`` (``1.4826 MAD`` of the 2 px border, e-; :func:`estimator.classic.border_statistics`);
- an SNR proxy ``20 log10(a / sqrt(a + n^2))`` dB with ``a`` the window's largest pixel above the
  border median.

Each cell's factor is the 68.27th percentile of ``|error| / sigma`` (both axes) of the held-out spots in
it, so that one sigma covers 68.27 % there; a cell with fewer than :data:`MIN_CELL_SPOTS` spots keeps
factor 1. The table is fitted by ``scripts/net_calibrate_sigma.py`` on validation splits (never the test
split the evaluation reports) and stored as JSON next to the checkpoint (``<stem>.sigma-calibration.json``)
with the checkpoint's SHA-256, which :func:`load_calibration` checks: a table made for another checkpoint
is refused. Positions are untouched.
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from simulator import validate

__all__ = ["SigmaCalibration", "window_keys", "calibration_path", "load_calibration", "FORMAT", "MIN_CELL_SPOTS",
           "COVERAGE"]

FORMAT = "doublespot-sigma-calibration/1"
#: Cells with fewer held-out spots keep factor 1.
MIN_CELL_SPOTS = 100
#: One-sigma coverage of a normal error.
COVERAGE = math.erf(1.0 / math.sqrt(2.0))


def window_keys(windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(snr_proxy_db, border_noise_e)``, each ``(B,)``, of ``(B, H, W)`` windows in e- (module notes)."""
    from estimator.classic import border_statistics

    background, noise = border_statistics(np.asarray(windows, dtype=np.float64), 2)
    peak = np.maximum(windows.max(axis=(1, 2)) - background, 1e-3)
    snr = 20.0 * np.log10(peak / np.sqrt(peak + noise ** 2))
    return snr, noise


def _cells(windows: np.ndarray, snr_edges_db: Any, noise_edges_e: Any) -> tuple[np.ndarray, np.ndarray]:
    snr, noise = window_keys(windows)
    return np.digitize(snr, snr_edges_db), np.digitize(noise, noise_edges_e)


def calibration_path(checkpoint: str | Path) -> Path:
    """Where the calibration of ``checkpoint`` lives: ``<folder>/<stem>.sigma-calibration.json``."""
    path = Path(checkpoint)
    return path.with_name(path.stem + ".sigma-calibration.json")


@dataclasses.dataclass(frozen=True)
class SigmaCalibration:
    """A table of sigma factors over the SNR proxy (rows) and the border noise (columns).

    Attributes
    ----------
    snr_edges_db, noise_edges_e : tuple of float
        Inner bin edges (increasing); ``len + 1`` bins each, the outer ones open.
    factors : tuple of tuple of float
        ``(len(snr_edges_db) + 1, len(noise_edges_e) + 1)`` multipliers of sigma, each > 0.
    checkpoint_sha256 : str
        The checkpoint the table was fitted for.
    fitted_on : dict
        Provenance: data sets and splits (with their manifest SHA-256), spots per cell, command.
    """

    snr_edges_db: tuple[float, ...]
    noise_edges_e: tuple[float, ...]
    factors: tuple[tuple[float, ...], ...]
    checkpoint_sha256: str
    fitted_on: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("snr_edges_db", "noise_edges_e"):
            edges = np.asarray(getattr(self, name), dtype=np.float64)
            if edges.ndim != 1 or not np.all(np.isfinite(edges)) or np.any(np.diff(edges) <= 0):
                raise validate.fail(name, "a list of finite, increasing bin edges", getattr(self, name))
        table = np.asarray(self.factors, dtype=np.float64)
        shape = (len(self.snr_edges_db) + 1, len(self.noise_edges_e) + 1)
        if table.shape != shape or not np.all(np.isfinite(table)) or np.any(table <= 0):
            raise validate.fail("factors", f"a {shape[0]} x {shape[1]} table of finite factors > 0", self.factors)

    def cells(self, windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row and column of each window's cell, ``(B,)`` int each."""
        return _cells(windows, self.snr_edges_db, self.noise_edges_e)

    def apply(self, windows: np.ndarray, sigma_xy: np.ndarray) -> np.ndarray:
        """``sigma_xy`` ``(B, 2)`` times each window's factor (an infinite sigma stays infinite)."""
        rows, cols = self.cells(windows)
        return sigma_xy * np.asarray(self.factors)[rows, cols][:, None]

    @classmethod
    def fit(cls, windows: np.ndarray, errors: np.ndarray, sigma_xy: np.ndarray, snr_edges_db: Any,
            noise_edges_e: Any, checkpoint_sha256: str, fitted_on: dict | None = None) -> "SigmaCalibration":
        """Fit the factors on held-out spots: ``errors`` and ``sigma_xy`` ``(B, 2)`` of unflagged spots of
        ``windows`` ``(B, H, W)`` (module notes)."""
        z = np.abs(np.asarray(errors, dtype=np.float64) / np.asarray(sigma_xy, dtype=np.float64))
        snr_edges, noise_edges = tuple(float(v) for v in snr_edges_db), tuple(float(v) for v in noise_edges_e)
        rows, cols = _cells(windows, snr_edges, noise_edges)
        factors = np.ones((len(snr_edges) + 1, len(noise_edges) + 1))
        counts = np.zeros(factors.shape, dtype=np.int64)
        for r in range(factors.shape[0]):
            for c in range(factors.shape[1]):
                sel = (rows == r) & (cols == c)
                counts[r, c] = int(sel.sum())
                if counts[r, c] >= MIN_CELL_SPOTS:
                    factors[r, c] = float(np.quantile(z[sel].ravel(), COVERAGE))
        info = dict(fitted_on or {}, spots_per_cell=counts.tolist(), min_cell_spots=MIN_CELL_SPOTS)
        return cls(snr_edges, noise_edges, tuple(tuple(float(v) for v in row) for row in factors), checkpoint_sha256,
                   info)

    def to_json(self) -> str:
        return json.dumps({"format": FORMAT, **dataclasses.asdict(self)}, indent=1) + "\n"


def load_calibration(path: str | Path, checkpoint: str | Path) -> SigmaCalibration:
    """Read the calibration at ``path`` and check that it was fitted for ``checkpoint``.

    Raises
    ------
    simulator.errors.UsageError
        Naming the file: unreadable, not this format, or fitted for another checkpoint (the fix: rerun
        ``scripts/net_calibrate_sigma.py`` for this checkpoint, or ``sigma_calibration="off"``).
    """
    from simulator.io.atomic import file_sha256

    path = Path(path)
    try:
        raw = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise validate.fail("sigma_calibration", "a readable calibration JSON file", str(path)) from err
    if not isinstance(raw, dict) or raw.get("format") != FORMAT:
        raise validate.fail("sigma_calibration", f"a {FORMAT!r} file", str(path))
    try:
        cal = SigmaCalibration(tuple(raw["snr_edges_db"]), tuple(raw["noise_edges_e"]),
                               tuple(tuple(r) for r in raw["factors"]), str(raw["checkpoint_sha256"]),
                               dict(raw.get("fitted_on") or {}))
    except (KeyError, TypeError) as err:
        raise validate.fail("sigma_calibration", f"a complete {FORMAT!r} file (missing {err})", str(path)) from err
    actual = file_sha256(checkpoint)
    if cal.checkpoint_sha256 != actual:
        raise validate.fail(
            "sigma_calibration", f"a table fitted for checkpoint {str(checkpoint)!r} (sha256 {actual[:12]}...; this one "
            f"was fitted for {cal.checkpoint_sha256[:12]}...): rerun scripts/net_calibrate_sigma.py or set "
            "sigma_calibration='off'", str(path))
    return cal
