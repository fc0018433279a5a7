"""Exact Poisson shot noise for a frame whose pixels mostly share one expected value.

A full frame is 4 M pixels, and outside the few spot windows every pixel expects the same count (the
background level). NumPy's ``Generator.poisson`` spends ~130 ns per pixel on a large array (PTRS
rejection for lambda >= 10), which would dominate a frame. For the flat pixels the draws are instead
made by inversion: ``k = #{j : F(j) <= u}`` with ``F`` the float64 Poisson CDF of the level and
``u = (r >> 11) 2**-53`` uniform on ``[0, 1)`` from one raw 64-bit word ``r`` of the generator's bit
generator (the construction of ``Generator.random``). The top 16 bits of ``r`` pick a cell of a guide
table that holds the count for the whole cell (one gather per pixel); the ~40 cells that hold a step
of ``F`` fall back to a binary search on ``u``. This is the Poisson distribution
itself, not an approximation: its only departure is the float64 resolution of ``u`` and ``F``
(~1e-16 in probability, the same as NumPy's own sampler). The lit pixels (the windows) then get
``Generator.poisson`` of their own expected values.

Draw order on the generator, fixed: one raw 64-bit word per frame pixel in C order (none when the
level is 0, where every count is 0), then one ``poisson`` per lit pixel in C order. Levels above
:data:`MAX_TABLE_LEVEL` use ``Generator.poisson`` on the whole frame.
"""
from __future__ import annotations

import functools

import numpy as np
from scipy import stats

__all__ = ["MAX_TABLE_LEVEL", "GUIDE_CELLS", "poisson_inverse_table", "flat_max_count", "flat_poisson",
           "frame_shot_noise"]

#: Largest flat level (e-) drawn by inversion; its CDF table has about ``level + 10 sqrt(level)`` entries.
MAX_TABLE_LEVEL = 1.0e4
#: Cells of the guide table (a power of two, so ``u * GUIDE_CELLS`` is exact).
_GUIDE_BITS = 16
GUIDE_CELLS = 1 << _GUIDE_BITS


@functools.lru_cache(maxsize=32)
def poisson_inverse_table(level_e: float) -> tuple[np.ndarray, np.ndarray]:
    """``(cdf, guide)`` for inverting the Poisson CDF of mean ``level_e`` (0 < level <= MAX_TABLE_LEVEL).

    ``cdf[j] = P(X <= j)`` (float64) up to the first ``j`` where it rounds to 1, so every ``u < 1`` maps
    inside the table. ``guide[c]`` (float64) is the count for every ``u`` in ``[c, c + 1) / GUIDE_CELLS``,
    or -1 where a step of the CDF falls inside that cell.
    """
    if not 0.0 < level_e <= MAX_TABLE_LEVEL:
        raise ValueError(f"level_e={level_e!r} must be in (0, {MAX_TABLE_LEVEL:g}] e- for the inversion table")
    top = int(level_e + 40.0 * np.sqrt(level_e) + 60.0)
    cdf = stats.poisson.cdf(np.arange(top + 1), level_e)
    ones = np.flatnonzero(cdf >= 1.0)
    if ones.size == 0:
        raise ValueError(f"Poisson CDF of level_e={level_e!r} did not reach 1 within {top} counts")
    cdf = np.ascontiguousarray(cdf[: ones[0] + 1])
    cells = np.arange(GUIDE_CELLS, dtype=np.float64)
    lo = np.searchsorted(cdf, cells / GUIDE_CELLS, side="right")
    hi = np.searchsorted(cdf, np.nextafter((cells + 1.0) / GUIDE_CELLS, 0.0), side="right")
    guide = np.where(lo == hi, lo, -1).astype(np.float64)
    return cdf, guide


@functools.lru_cache(maxsize=32)
def _guide32(level_e: float) -> np.ndarray:
    # Counts below 2**24 are exact in float32; the table's largest is ~level + 40 sqrt(level) + 60.
    return poisson_inverse_table(level_e)[1].astype(np.float32)


def flat_max_count(level_e: float) -> int:
    """The largest count :func:`flat_poisson` can return for ``level_e`` (the end of its CDF table)."""
    return 0 if level_e == 0.0 else poisson_inverse_table(float(level_e))[0].size - 1


def flat_poisson(level_e: float, size: int, rng: np.random.Generator, dtype=np.float64) -> np.ndarray:
    """``size`` Poisson(``level_e``) counts by inversion of ``size`` raw words (see module notes).

    ``dtype`` float64 (default) or float32: the same integer counts (exact in both), float32 gathered
    from a float32 copy of the guide table, which halves the memory traffic of the gather.
    """
    dtype = np.dtype(dtype)
    if dtype not in (np.float64, np.float32):
        raise ValueError(f"dtype={dtype} must be float64 or float32")
    if level_e == 0.0:
        return np.zeros(size, dtype=dtype)
    cdf, guide = poisson_inverse_table(float(level_e))
    if dtype == np.float32:
        guide = _guide32(float(level_e))
    raw = rng.bit_generator.random_raw(size)
    counts = guide[(raw >> np.uint64(64 - _GUIDE_BITS)).view(np.int64)]
    steps = np.flatnonzero(counts < 0.0)
    u = (raw[steps] >> np.uint64(11)).astype(np.float64) * 2.0**-53
    counts[steps] = np.searchsorted(cdf, u, side="right")
    return counts


def frame_shot_noise(expected_e: np.ndarray, lit: np.ndarray, level_e: float,
                     rng: np.random.Generator) -> np.ndarray:
    """Poisson counts of a frame whose unlit pixels all expect exactly ``level_e``.

    Parameters
    ----------
    expected_e : numpy.ndarray, (H, W) float64
        Expected photo-electrons per pixel (signal + background), finite, >= 0.
    lit : numpy.ndarray, (H, W) bool
        The pixels that may differ from ``level_e`` (the spot windows). The caller guarantees that
        ``expected_e == level_e`` everywhere else; those pixels are drawn from the level alone.
    level_e : float
        The common expected count of the unlit pixels, >= 0.
    rng : numpy.random.Generator
        Source of randomness, drawn in the fixed order of the module notes.

    Returns
    -------
    numpy.ndarray, (H, W) float64
        Integer-valued counts in e-, distributed as ``Poisson(expected_e)`` pixel by pixel, independent.
    """
    if expected_e.shape != lit.shape:
        raise ValueError(f"lit mask of shape {lit.shape} must match the frame's shape {expected_e.shape}")
    if not (np.isfinite(level_e) and level_e >= 0.0):
        raise ValueError(f"level_e={level_e!r} must be a finite count >= 0")
    if level_e > MAX_TABLE_LEVEL:
        return rng.poisson(expected_e).astype(np.float64)
    counts = flat_poisson(level_e, expected_e.size, rng).reshape(expected_e.shape)
    where = np.flatnonzero(lit)
    counts.ravel()[where] = rng.poisson(expected_e.ravel()[where])
    return counts
