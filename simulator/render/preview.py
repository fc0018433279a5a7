"""PNG preview of a frame: log-stretched full view, crops around the spots, truth positions marked.

The stretch is ``log10(1 + max(v - b, 0) / s)`` scaled to [0, 1], with ``b`` the frame's median (the
background or bias level) and ``s`` its robust noise (1.4826 MAD, at least 1e-6 of the range), so the
noise floor is dark and both bright spots and faint ghosts show. The full view is max-pooled to at most
``overview_px`` pixels a side, so a spot a few pixels wide stays visible. Each inset is a
``crop_px``-wide crop around one spot's truth position, drawn in frame pixels (pixel centres at
integers), with the paraxial truth marked by a cross. The overview is stretched after pooling, against
the pooled frame's own median and noise.
"""
from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["log_stretch", "preview_figure", "write_preview"]


def log_stretch(image: np.ndarray, level: float | None = None, noise: float | None = None) -> np.ndarray:
    """Stretch ``image`` to [0, 1] as in the module notes; ``level``/``noise`` default to median and MAD."""
    v = np.asarray(image, dtype=np.float64)
    b = float(np.median(v)) if level is None else float(level)
    if noise is None:
        noise = 1.4826 * float(np.median(np.abs(v - b)))
    s = max(float(noise), 1e-6 * max(float(v.max() - v.min()), 1.0))
    out = np.log10(1.0 + np.maximum(v - b, 0.0) / s)
    top = float(out.max())
    return out / top if top > 0 else out


def _pool(image: np.ndarray, size: int) -> tuple[np.ndarray, int]:
    k = max(1, int(np.ceil(max(image.shape) / size)))
    rows, cols = (image.shape[0] // k) * k, (image.shape[1] // k) * k
    pooled = image[:rows, :cols].reshape(rows // k, k, cols // k, k).max(axis=(1, 3))
    return pooled, k


def preview_figure(image: np.ndarray, truth: Mapping[str, Any], crop_px: int = 40, overview_px: int = 512,
                   max_insets: int = 4):
    """A matplotlib ``Figure`` of the frame (see the module notes); no global pyplot state is used."""
    from matplotlib.figure import Figure

    if image.ndim != 2:
        raise ValueError(f"image must be 2-D [row, col], got shape {image.shape}")
    if crop_px < 4:
        raise ValueError(f"crop_px={crop_px} must be >= 4")
    spots = list(truth.get("spots", []))
    shown = spots[:max_insets]
    fig = Figure(figsize=(6.0 + 2.6 * max(1, (len(shown) + 1) // 2), 6.0), dpi=120)
    grid = fig.add_gridspec(2, 1 + max(1, (len(shown) + 1) // 2), width_ratios=[2.3] + [1.0] * max(
        1, (len(shown) + 1) // 2))
    ax = fig.add_subplot(grid[:, 0])
    pooled, k = _pool(np.asarray(image, dtype=np.float64), overview_px)
    pooled = log_stretch(pooled)
    rows, cols = image.shape
    ax.imshow(pooled, cmap="magma", vmin=0.0, vmax=1.0, interpolation="nearest",
              extent=(-0.5, pooled.shape[1] * k - 0.5, pooled.shape[0] * k - 0.5, -0.5))
    for n, spot in enumerate(spots):
        x, y = spot["position_px"]
        ax.plot([x], [y], marker="o", markersize=14, markerfacecolor="none",
                markeredgecolor="cyan" if n < 2 else "lime", linewidth=0)
        if n < max_insets:
            ax.annotate(spot["path"], (x, y), xytext=(8, -8 - 10 * n), textcoords="offset points",
                        color="white", fontsize=7)
    name = truth.get("scene_name", "")
    spacing = truth.get("spacing_px")
    title = f"{name} frame {truth.get('frame_index', '?')}"
    if spacing is not None:
        title += f"  spacing {spacing:.6f} px"
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x (column, px)", fontsize=8)
    ax.set_ylabel("y (row, px)", fontsize=8)
    ax.tick_params(labelsize=7)
    half = crop_px // 2
    for n, spot in enumerate(shown):
        x, y = spot["position_px"]
        c0, r0 = int(round(x)) - half, int(round(y)) - half
        c0c, r0c = max(c0, 0), max(r0, 0)
        c1, r1 = min(c0 + crop_px, cols), min(r0 + crop_px, rows)
        inset = fig.add_subplot(grid[n % 2, 1 + n // 2])
        if c1 > c0c and r1 > r0c:
            crop = image[r0c:r1, c0c:c1]
            inset.imshow(log_stretch(crop, level=float(np.median(image))), cmap="magma",
                         interpolation="nearest", extent=(c0c - 0.5, c1 - 0.5, r1 - 0.5, r0c - 0.5))
        inset.plot([x], [y], marker="+", markersize=12, color="cyan", markeredgewidth=1.2)
        inset.set_title(f"{spot['path']}  ({x:.3f}, {y:.3f})\n{spot.get('power', 0.0):.4g} e-", fontsize=7)
        inset.tick_params(labelsize=6)
    fig.tight_layout()
    return fig


def write_preview(frame_path: str | os.PathLike, png_path: str | os.PathLike, **kwargs: Any) -> None:
    """Read the EXR frame at ``frame_path`` and write its preview PNG to ``png_path`` (atomically)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from ..io import read_frame
    from ..io.atomic import save_figure

    image, truth = read_frame(frame_path)
    fig = preview_figure(image, truth, **kwargs)
    FigureCanvasAgg(fig)
    save_figure(fig, png_path)
