"""Loading the data-set shards into tensors, and fitting the network's input normalisation.

A data set is a folder written by ``doublespot dataset``: ``manifest.json`` and ``{split}-{k:03d}.npz``
shards (split in train / val / test) with arrays ``windows`` (n, 32, 32) float32 photo-electrons,
``seidel`` (n, 5) rad, ``bias_xy`` (n, 2) px = CoG - truth (x = column, y = row), among others.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from estimator.net.model import N_SEIDEL, WINDOW_PX, Normalisation

SPLITS = ("train", "val", "test")
_ARRAYS = ("windows", "seidel", "bias_xy", "index")


@dataclass(frozen=True)
class SpotTensors:
    """One split in memory.

    Attributes
    ----------
    windows : Tensor (n, 32, 32) float32
        Photo-electrons, indexed [row, col]. float32 as in the shards (counts below 2**24 are exact).
    seidel : Tensor (n, 5) float32
        Seidel coefficients in radians; float32 suffices for a network input (relative error 6e-8).
    bias_px : Tensor (n, 2) float32
        Regression target (dx, dy) = CoG - truth in pixels; float32 resolves 1e-6 px at a 10 px bias.
    index : Tensor (n,) int64
        Global sample index.
    """

    windows: torch.Tensor
    seidel: torch.Tensor
    bias_px: torch.Tensor
    index: torch.Tensor

    def __len__(self) -> int:
        return int(self.windows.shape[0])

    def to(self, device: str | torch.device) -> "SpotTensors":
        return SpotTensors(*(t.to(device) for t in (self.windows, self.seidel, self.bias_px, self.index)))


def shard_paths(data_dir: str | Path, split: str) -> list[Path]:
    """Sorted shard files of ``split``; raises if the folder or the split is missing."""
    if split not in SPLITS:
        raise ValueError(f"split = {split!r}: must be one of {SPLITS}")
    data_dir = Path(data_dir)
    if not (data_dir / "manifest.json").is_file():
        raise ValueError(f"data_dir = {str(data_dir)!r}: no manifest.json (not a data set folder)")
    paths = sorted(data_dir.glob(f"{split}-*.npz"))
    if not paths:
        raise ValueError(f"data_dir = {str(data_dir)!r}: no {split}-*.npz shards")
    return paths


def manifest_hash(data_dir: str | Path) -> str:
    """SHA-256 (hex) of the data set's ``manifest.json`` bytes: identifies the data set in checkpoints."""
    path = Path(data_dir) / "manifest.json"
    if not path.is_file():
        raise ValueError(f"data_dir = {str(data_dir)!r}: no manifest.json")
    return hashlib.sha256(path.read_bytes()).hexdigest()


def load_split(data_dir: str | Path, split: str, limit: int | None = None) -> SpotTensors:
    """Load the first ``limit`` samples (all when None) of ``split``, shards in file-name order."""
    if limit is not None and limit < 1:
        raise ValueError(f"limit = {limit}: must be >= 1 or None")
    parts: dict[str, list[np.ndarray]] = {name: [] for name in _ARRAYS}
    n = 0
    for path in shard_paths(data_dir, split):
        with np.load(path) as shard:
            missing = [name for name in _ARRAYS if name not in shard.files]
            if missing:
                raise ValueError(f"shard {str(path)!r}: missing arrays {missing}")
            take = len(shard["index"]) if limit is None else min(len(shard["index"]), limit - n)
            for name in _ARRAYS:
                parts[name].append(shard[name][:take])
        n += take
        if limit is not None and n >= limit:
            break
    windows = np.concatenate(parts["windows"]).astype(np.float32, copy=False)
    seidel = np.concatenate(parts["seidel"])
    bias = np.concatenate(parts["bias_xy"])
    if windows.shape[1:] != (WINDOW_PX, WINDOW_PX) or seidel.shape[1:] != (N_SEIDEL,) or bias.shape[1:] != (2,):
        raise ValueError(
            f"data set {str(data_dir)!r} split {split!r}: shapes windows {windows.shape}, seidel {seidel.shape}, "
            f"bias_xy {bias.shape}; expected (n, {WINDOW_PX}, {WINDOW_PX}), (n, {N_SEIDEL}), (n, 2)"
        )
    return SpotTensors(
        windows=torch.from_numpy(windows),
        seidel=torch.from_numpy(seidel.astype(np.float32)),
        bias_px=torch.from_numpy(bias.astype(np.float32)),
        index=torch.from_numpy(np.concatenate(parts["index"]).astype(np.int64)),
    )


def fit_normalisation(train: SpotTensors, seidel_scale_rad: float = 4.0 * math.pi) -> Normalisation:
    """Fit the preprocessing constants on the training split.

    ``image_mean`` / ``image_std``: mean and standard deviation of all peak-normalised pixels (windows
    divided by their maximum), accumulated in float64. ``bias_scale_px``: root-mean-square of the bias
    components, so that the regression target has unit scale.
    """
    if len(train) == 0:
        raise ValueError("train split is empty: cannot fit the normalisation")
    total, total_sq, count = 0.0, 0.0, 0
    for start in range(0, len(train), 4096):
        w = train.windows[start : start + 4096].to(torch.float64)
        x = w / w.amax(dim=(-2, -1), keepdim=True).clamp_min(1e-6)
        total += float(x.sum())
        total_sq += float((x * x).sum())
        count += x.numel()
    mean = total / count
    std = math.sqrt(max(total_sq / count - mean * mean, 0.0))
    bias_rms = float(train.bias_px.to(torch.float64).pow(2).mean().sqrt())
    return Normalisation(
        image_mean=mean,
        image_std=std if std > 0.0 else 1.0,
        seidel_scale_rad=seidel_scale_rad,
        bias_scale_px=bias_rms if bias_rms > 0.0 else 1.0,
    )
