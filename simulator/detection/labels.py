"""Main/ghost labels and front/rear/ghost paths for spots ranked by flux.

Rules (documented in ``docs/detection.md``):

1. Main or ghost. With the flux cut ``r`` (:attr:`DetectionParams.main_ghost_ratio`: from the traced
   power ratios when the scene declares ghosts), a spot is a main candidate when its flux is at least
   ``r`` times the brightest spot's; the two brightest candidates are ``main``, every other spot is
   ``ghost``. A ghost is therefore never main, and at most two spots are.
2. Front or rear. With a traced layout, two main spots ``a``, ``b`` are ordered along the expected
   front-to-rear vector ``d = rear - front``: ``a`` is front when ``(b - a) . d > 0``. This uses only the
   relative geometry, which jitter and drift (moving both spots together) leave unchanged. A lone main
   spot takes the path of the nearer expected main spot. Without a layout the brighter main spot is
   ``front`` (the front reflection carries ``R``, the rear one ``T^2 R'``, less at every incidence).
3. Ghost paths. With a layout, the expected ghosts are shifted by the mean offset between the detected
   and the expected main spots; a ghost takes the path of the nearest one within
   ``ghost_match_radius_px`` (each at most once), otherwise its path is ``None``.
"""
from __future__ import annotations

import numpy as np

from .config import DetectionParams

__all__ = ["assign_labels"]


def assign_labels(xy: np.ndarray, flux: np.ndarray, params: DetectionParams) -> tuple[list[str], list[str | None]]:
    """Labels (``"main"``/``"ghost"``) and paths for spots sorted by decreasing flux.

    Parameters
    ----------
    xy : numpy.ndarray, float64, shape (N, 2)
        Frame ``(x, y)`` px of the spots, sorted by decreasing ``flux``.
    flux : numpy.ndarray, float64, shape (N,)
        Background-subtracted flux, decreasing.
    params : DetectionParams
        Flux cut and optional layout.

    Returns
    -------
    (labels, paths) : lists of length N
    """
    n = len(flux)
    labels = ["ghost"] * n
    paths: list[str | None] = [None] * n
    if n == 0:
        return labels, paths
    cut = params.main_ghost_ratio * float(flux[0])
    mains = [k for k in range(n) if flux[k] >= cut][:2]
    for k in mains:
        labels[k] = "main"
    layout = params.layout
    if layout is None:
        for k, path in zip(mains, ("front", "rear")):
            paths[k] = path
        return labels, paths
    front, rear = layout.spot("front"), layout.spot("rear")
    expected = {"front": np.array([front.x_px, front.y_px]), "rear": np.array([rear.x_px, rear.y_px])}
    if len(mains) == 2:
        a, b = mains
        d = expected["rear"] - expected["front"]
        if float(np.dot(xy[b] - xy[a], d)) > 0.0:
            paths[a], paths[b] = "front", "rear"
        else:
            paths[a], paths[b] = "rear", "front"
    else:
        k = mains[0]
        near = min(expected, key=lambda p: float(np.hypot(*(xy[k] - expected[p]))))
        paths[k] = near
    shift = np.mean([xy[k] - expected[paths[k]] for k in mains], axis=0)
    free = {g.path: np.array([g.x_px, g.y_px]) + shift for g in layout.ghosts}
    for k in range(n):
        if labels[k] != "ghost" or not free:
            continue
        path, dist = min(((p, float(np.hypot(*(xy[k] - pos)))) for p, pos in free.items()), key=lambda t: t[1])
        if dist <= params.ghost_match_radius_px:
            paths[k] = path
            del free[path]
    return labels, paths
