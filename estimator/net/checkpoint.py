"""Checkpoint files of the network: what they hold, atomic writing, and rebuilding the model.

A checkpoint is a ``torch.save`` dict with keys:

``format``            checkpoint format version (int)
``model``             ``state_dict`` of :class:`AberrationConditionedNet` (includes the normalisation buffers)
``net_config``        :class:`NetConfig` as a dict
``normalisation``     :class:`Normalisation` as a dict (the same values as the buffers, readable without torch)
``train_config``      the full training configuration as a dict
``manifest_hash``     SHA-256 of the data set's ``manifest.json``
``epoch``             last completed epoch (0-based)
``optimizer``, ``scheduler``   their ``state_dict``s
``rng``               states of the global torch generator (dropout), the shuffling and the noise generators
``best_val_rmse_px``, ``best_epoch``, ``bad_epochs``, ``history``, ``wall_s``   early-stopping state and record
``torch_version``     the torch version that wrote it
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from estimator.net.model import AberrationConditionedNet, NetConfig, Normalisation

CHECKPOINT_FORMAT = 1


def save_checkpoint(state: dict[str, Any], path: str | Path) -> None:
    """Write ``state`` to ``path`` atomically (temporary file + rename), so a crash leaves the old file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`; raises ValueError if it is not one."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"checkpoint = {str(path)!r}: no such file")
    state = torch.load(path, map_location=map_location, weights_only=False)
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        found = state.get("format") if isinstance(state, dict) else type(state).__name__
        raise ValueError(f"checkpoint = {str(path)!r}: format {found!r}, expected {CHECKPOINT_FORMAT}")
    return state


def model_from_checkpoint(state: dict[str, Any]) -> AberrationConditionedNet:
    """Rebuild the network (architecture, normalisation and weights) from a loaded checkpoint."""
    model = AberrationConditionedNet(
        NetConfig.from_dict(state["net_config"]), Normalisation(**state["normalisation"])
    )
    model.load_state_dict(state["model"])
    return model


RELEASE_DROPPED_KEYS = ("optimizer", "scheduler", "rng")


def release_checkpoint(source: str | Path, destination: str | Path) -> dict[str, Any]:
    """Write the inference part of a training checkpoint: everything but the optimizer, scheduler and RNG
    states (which only a resumed training run needs). Returns the written state."""
    state = load_checkpoint(source)
    released = {k: v for k, v in state.items() if k not in RELEASE_DROPPED_KEYS}
    save_checkpoint(released, destination)
    return released
