"""Loading the data-set shards into tensors, and fitting the network's input normalisation.

A data set is a folder written by ``doublespot dataset``: ``manifest.json`` and ``{split}-{k:03d}.npz``
shards (split in train / val / test) with arrays ``windows`` (n, 32, 32) float32 photo-electrons,
``seidel`` (n, 5) rad, ``bias_xy`` (n, 2) px = CoG - truth (x = column, y = row), among others.
"""
from __future__ import annotations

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


def open_dataset(data_dir: str | Path):
    """The checked data set in ``data_dir`` (:meth:`simulator.dataset.model.Dataset.open`); a failure is
    raised as the same error class with ``data_dir: `` in front."""
    from simulator.dataset.model import Dataset
    from simulator.errors import InputError

    try:
        return Dataset.open(data_dir)
    except InputError as error:
        raise type(error)(f"data_dir: {error}") from None


def shard_paths(data_dir: str | Path, split: str) -> list[Path]:
    """The shard files of ``split`` that ``manifest.json`` lists, in its order, each checked against the
    manifest's sha256 first (:meth:`simulator.dataset.model.Dataset.verified_paths`): files the manifest
    does not list are never used, and an unfinished data set is refused. Raises a ``ValueError`` naming
    the folder, the split or the file."""
    from simulator.errors import InputError

    if split not in SPLITS:
        raise ValueError(f"split = {split!r}: must be one of {SPLITS}")
    dataset = open_dataset(data_dir)
    try:
        return dataset.verified_paths(split)
    except InputError as error:
        raise type(error)(f"data_dir: {error}") from None


def manifest_hash(data_dir: str | Path) -> str:
    """SHA-256 (hex) of the data set's ``manifest.json`` bytes: identifies the data set in checkpoints
    (:attr:`simulator.dataset.model.Dataset.manifest_sha256` of the checked manifest)."""
    return open_dataset(data_dir).manifest_sha256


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


def dataset_config(data_dir: str | Path) -> dict:
    """The generator settings of a data set: the manifest's ``config`` (``doublespot dataset``), or for a
    set cut from campaign frames (``doublespot dataset-from-campaign``) its ``optics`` (no ``config``;
    its priors are window-frame, so no ``random_azimuth``): :meth:`DatasetManifest.generator_settings
    <simulator.dataset.model.DatasetManifest.generator_settings>` of the checked manifest."""
    return open_dataset(data_dir).manifest.generator_settings()


def load_robust_split(data_dir: str | Path, split: str, limit: int | None = None,
                      start_input: bool = False) -> SpotTensors:
    """One split prepared for the robust design (``estimator.net.inputs``): ``windows`` are the prepared
    windows, ``seidel`` the ``(n, 8)`` condition (``(n, 10)`` with ``start_input``), ``bias_px`` the target
    offset ``truth + tilt - start``.

    Positions and the target are formed in float64 and stored as float32 (a target of a few px keeps
    ~1e-6 px). The azimuth is the shards' ``azimuth_rad`` where the generator drew random azimuths (its
    ``config.random_azimuth``) or used one fixed azimuth (``config.azimuth_rad``), priors in the field frame;
    else 0: a set cut from campaign frames holds window-frame priors already (``doublespot
    dataset-from-campaign``), which must not be rotated again.
    """
    from estimator.net.inputs import prepare

    if limit is not None and limit < 1:
        raise ValueError(f"limit = {limit}: must be >= 1 or None")
    config = dataset_config(data_dir)
    p = float(config.get("pixels_per_lambda_f_over_d", 1.5))
    rotated = bool(config.get("random_azimuth", False)) or config.get("azimuth_rad") is not None
    parts: dict[str, list[np.ndarray]] = {"windows": [], "seidel": [], "bias_px": [], "index": []}
    n = 0
    for path in shard_paths(data_dir, split):
        with np.load(path) as shard:
            missing = [name for name in ("windows", "seidel", "truth_xy", "index") if name not in shard.files]
            if missing:
                raise ValueError(f"shard {str(path)!r}: missing arrays {missing}")
            take = len(shard["index"]) if limit is None else min(len(shard["index"]), limit - n)
            windows = shard["windows"][:take].astype(np.float64)
            seidel = shard["seidel"][:take].astype(np.float64)
            truth = shard["truth_xy"][:take].astype(np.float64)
            azimuth = shard["azimuth_rad"][:take] if rotated else np.zeros(take)
            index = shard["index"][:take]
        prepared = prepare(windows, seidel, azimuth, p, start_input)
        parts["windows"].append(prepared.windows)
        parts["seidel"].append(prepared.condition)
        parts["bias_px"].append((truth + prepared.tilt_xy - prepared.start_xy).astype(np.float32))
        parts["index"].append(index.astype(np.int64))
        n += take
        if limit is not None and n >= limit:
            break
    return SpotTensors(*(torch.from_numpy(np.concatenate(parts[k])) for k in ("windows", "seidel", "bias_px", "index")))


def fit_robust_normalisation(train: SpotTensors, seidel_scale_rad: float = 4.0 * math.pi) -> Normalisation:
    """Preprocessing constants of the robust design: mean and standard deviation of the prepared pixels,
    and the RMS of the target offset components (accumulated in float64)."""
    if len(train) == 0:
        raise ValueError("train split is empty: cannot fit the normalisation")
    x = train.windows.to(torch.float64)
    mean, std = float(x.mean()), float(x.std())
    scale = float(train.bias_px.to(torch.float64).pow(2).mean().sqrt())
    return Normalisation(image_mean=mean, image_std=std if std > 0 else 1.0, seidel_scale_rad=seidel_scale_rad,
                         bias_scale_px=scale if scale > 0 else 1.0)


def input_range(train: SpotTensors) -> dict[str, list[float]]:
    """The training range of the robust design's condition: per-component ``[min, max]`` of the ``(n, 8)``
    condition (six aberration components in rad, two level features), for the ``OUT_OF_RANGE`` flag."""
    c = train.seidel.to(torch.float64)
    return {"condition_min": c.amin(dim=0).tolist(), "condition_max": c.amax(dim=0).tolist()}
