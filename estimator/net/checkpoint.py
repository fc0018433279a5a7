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

import io
import pickle
import zipfile
from pathlib import Path
from typing import Any

import torch

from estimator.net.model import AberrationConditionedNet, NetConfig, Normalisation

CHECKPOINT_FORMAT = 1


SAFE_GLOBALS: tuple[type, ...] = (torch.torch_version.TorchVersion,)
"""The only non-builtin type a checkpoint holds (``torch_version`` as ``torch.__version__`` wrote it):
allowlisted for ``torch.load(weights_only=True)``, which unpickles nothing else beyond tensors, dicts,
lists, tuples, numbers, strings and ``None``."""


def save_checkpoint(state: dict[str, Any], path: str | Path) -> None:
    """Write ``state`` to ``path`` atomically (:func:`simulator.io.atomic.atomic_write_bytes`: temporary file,
    fsync, rename), so a crash leaves the old file."""
    from simulator.io.atomic import atomic_write_bytes

    buffer = io.BytesIO()
    torch.save(state, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint` with ``torch.load(weights_only=True)``
    (no arbitrary code runs; :data:`SAFE_GLOBALS` is the allowlist).

    Raises
    ------
    FileNotFoundError
        Naming the path when nothing is there.
    simulator.errors.InputError
        Naming the path when it is a folder, an unreadable, truncated or corrupt file, a file holding
        objects beyond the allowlist, or not a checkpoint of this format (a ``ValueError``).
    """
    from simulator.errors import InputError

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"checkpoint = {str(path)!r}: no such file")
    if path.is_dir():
        raise InputError(f"checkpoint = {str(path)!r} is a folder, not a checkpoint file (pass its best.pt or last.pt)")
    try:
        with torch.serialization.safe_globals(list(SAFE_GLOBALS)):
            state = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as error:
        text = str(error).split("WeightsUnpickler error:")[-1].strip()
        first = text.splitlines()[0] if text else ""
        if "Unsupported global" in first:  # e.g. "Unsupported global: GLOBAL builtins.exec was not an allowed ..."
            what = first.split("Unsupported global:")[-1].split(" was not")[0].strip()
            raise InputError(f"checkpoint = {str(path)!r} holds objects a checkpoint never holds ({what}); it was "
                             "refused unread (torch.load weights_only=True)") from None
        raise InputError(f"checkpoint = {str(path)!r} is truncated or corrupt, not a readable torch checkpoint "
                         f"({first})") from None
    except (RuntimeError, EOFError, ValueError, KeyError, AttributeError, TypeError, OSError,
            zipfile.BadZipFile) as error:
        if isinstance(error, PermissionError):
            raise
        raise InputError(f"checkpoint = {str(path)!r} is truncated or corrupt, not a readable torch checkpoint "
                         f"({type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''})") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        found = state.get("format") if isinstance(state, dict) else type(state).__name__
        raise InputError(f"checkpoint = {str(path)!r}: format {found!r}, expected {CHECKPOINT_FORMAT} "
                         "(not a doublespot train checkpoint)")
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
