"""Inference with a trained network: position = CoG - predicted bias (paper eq. 6)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from estimator.net.checkpoint import load_checkpoint, model_from_checkpoint
from estimator.net.model import N_SEIDEL, WINDOW_PX


def check_inputs(windows: Any, priors: Any) -> tuple[np.ndarray, np.ndarray]:
    """``windows`` as an array of shape ``(B, 32, 32)`` and ``priors`` as float64 ``(B, 5)``, or
    ``ValueError`` naming the shape found and the one expected (the network's inputs, for PyTorch and
    onnxruntime alike)."""
    windows = np.asarray(windows)
    priors = np.asarray(priors, dtype=np.float64)
    if windows.ndim != 3 or windows.shape[1:] != (WINDOW_PX, WINDOW_PX):
        raise ValueError(f"windows shape {windows.shape}: expected (B, {WINDOW_PX}, {WINDOW_PX})")
    if priors.shape != (windows.shape[0], N_SEIDEL):
        raise ValueError(f"priors shape {priors.shape}: expected ({windows.shape[0]}, {N_SEIDEL})")
    return windows, priors


class NetPredictor:
    """Load a checkpoint and correct CoG positions with the predicted bias.

    Parameters
    ----------
    checkpoint : str or Path
        A ``best.pt`` / ``last.pt`` written by ``doublespot train``.
    device : str
        ``"cpu"`` (default) or ``"cuda[:k]"``.
    batch_size : int
        Windows per forward pass.

    Notes
    -----
    The network runs in float32 in eval mode under :func:`torch.no_grad`; the returned bias and positions
    are float64, and the subtraction ``cog - bias`` is done in float64 so that frame coordinates of order
    1e3 px keep their 1e-10 px resolution.
    """

    def __init__(self, checkpoint: str | Path, device: str = "cpu", batch_size: int = 1024) -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size = {batch_size}: must be >= 1")
        if device.startswith("cuda") and not torch.cuda.is_available():
            raise ValueError(f"device = {device!r}: CUDA is not available on this machine; use 'cpu'")
        state = load_checkpoint(checkpoint)
        self.checkpoint = Path(checkpoint)
        self.device = torch.device(device)
        self.batch_size = batch_size
        self.model = model_from_checkpoint(state).to(self.device).eval()
        self.condition = self.model.config.condition
        self.manifest_hash: str = state["manifest_hash"]
        self.epoch: int = state["epoch"]
        #: Validation RMSE (px) of the checkpoint's best epoch, None for a checkpoint without one.
        self.best_val_rmse_px: float | None = state.get("best_val_rmse_px")

    @torch.no_grad()
    def predict_bias(self, windows: np.ndarray, priors: np.ndarray) -> np.ndarray:
        """Predicted CoG bias (dx, dy) in pixels, float64 (B, 2), for windows (B, 32, 32) in photo-electrons
        ([row, col]) and Seidel priors (B, 5) in radians (ignored by a network trained without the
        condition token)."""
        windows, priors = check_inputs(windows, priors)
        out = np.empty((windows.shape[0], 2), dtype=np.float64)
        for start in range(0, windows.shape[0], self.batch_size):
            stop = start + self.batch_size
            w = torch.as_tensor(windows[start:stop], dtype=torch.float32, device=self.device)
            s = torch.as_tensor(priors[start:stop], dtype=torch.float32, device=self.device)
            out[start:stop] = self.model(w, s).to(torch.float64).cpu().numpy()
        return out

    def __call__(self, windows: np.ndarray, priors: np.ndarray, cog_xy: np.ndarray) -> np.ndarray:
        """Corrected positions ``cog_xy - bias`` (B, 2) float64, (x, y) in the frame of ``cog_xy`` (window or
        frame pixels: the bias is a displacement)."""
        cog_xy = np.asarray(cog_xy, dtype=np.float64)
        if cog_xy.shape != (np.shape(windows)[0], 2):
            raise ValueError(f"cog_xy shape {cog_xy.shape}: expected ({np.shape(windows)[0]}, 2)")
        return cog_xy - self.predict_bias(windows, priors)
