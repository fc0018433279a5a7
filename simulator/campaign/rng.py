"""Per-frame random generators that depend only on (campaign seed, frame index)."""
from __future__ import annotations

import numpy as np

__all__ = ["frame_rng"]


def _non_negative_int(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name}={value!r} must be an int >= 0")
    return int(value)


def frame_rng(seed: int, index: int) -> np.random.Generator:
    """The random generator of frame ``index`` of the campaign with seed ``seed``.

    Built on ``numpy.random.SeedSequence([seed, index])`` with PCG64, so frame ``index`` draws the same
    numbers whatever order, process or machine renders it, and different frames (or seeds) get
    statistically independent streams.  A renderer that needs several independent streams (noise,
    jitter, ...) takes them with ``frame_rng(seed, index).spawn(k)`` in a fixed order.

    Parameters
    ----------
    seed
        Campaign seed, an int >= 0.
    index
        Frame index, an int >= 0.

    Raises
    ------
    ValueError
        If ``seed`` or ``index`` is not a non-negative int.
    """
    entropy = [_non_negative_int("seed", seed), _non_negative_int("index", index)]
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy)))
