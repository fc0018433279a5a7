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
    ``ValueError`` naming the argument: its shape and the one expected, or its first non-finite entry (the
    network's inputs, for PyTorch and onnxruntime alike)."""
    windows = np.asarray(windows)
    priors = np.asarray(priors, dtype=np.float64)
    if windows.ndim != 3 or windows.shape[1:] != (WINDOW_PX, WINDOW_PX):
        raise ValueError(f"windows shape {windows.shape}: expected (B, {WINDOW_PX}, {WINDOW_PX})")
    if priors.shape != (windows.shape[0], N_SEIDEL):
        raise ValueError(f"priors shape {priors.shape}: expected ({windows.shape[0]}, {N_SEIDEL})")
    for name, arr in (("windows", windows), ("priors", priors)):
        bad = ~np.isfinite(arr)
        if bad.any():
            where = tuple(int(i) for i in np.argwhere(bad)[0])
            raise ValueError(f"{name}: entry {list(where)} is {arr[where]!r}; every entry must be finite "
                             f"({int(bad.sum())} non-finite in all)")
    return windows, priors


def batched(run: Any, first: np.ndarray, second: np.ndarray, batch_size: int, width: int) -> np.ndarray:
    """``(B, width)`` float64 of ``run(first[k], second[k])`` over batches of ``batch_size`` rows, the two
    inputs cast to float32 (the network's precision); shared by PyTorch and onnxruntime inference."""
    out = np.empty((first.shape[0], width), dtype=np.float64)
    for start in range(0, first.shape[0], batch_size):
        stop = start + batch_size
        out[start:stop] = run(np.ascontiguousarray(first[start:stop], dtype=np.float32),
                              np.ascontiguousarray(second[start:stop], dtype=np.float32))
    return out


#: Relative margin beyond the training range of each condition component before ``OUT_OF_RANGE`` is set
#: (of the component's span, so a prior at the edge of the training range is not flagged).
RANGE_MARGIN = 0.02


def out_of_range(condition: np.ndarray, input_range: dict[str, list[float]] | None) -> np.ndarray:
    """``(B,)`` bool: a condition component outside the training ``[min, max]`` widened by ``RANGE_MARGIN``."""
    if input_range is None:
        return np.zeros(condition.shape[0], dtype=bool)
    lo = np.asarray(input_range["condition_min"], dtype=np.float64)
    hi = np.asarray(input_range["condition_max"], dtype=np.float64)
    pad = RANGE_MARGIN * (hi - lo)
    c = np.asarray(condition, dtype=np.float64)
    return ((c < lo - pad) | (c > hi + pad)).any(axis=1)


PRECISIONS = ("float32", "bfloat16")
"""Arithmetic of the network's forward pass (``NetPredictor(precision=...)``)."""


def native_bfloat16(device: torch.device) -> bool:
    """Whether ``device`` computes bfloat16 natively (a CPU with AVX512-BF16 or AMX for oneDNN, a CUDA
    device that supports it); elsewhere bfloat16 is emulated and slower than float32."""
    if device.type == "cuda":
        return bool(torch.cuda.is_bf16_supported())
    return bool(torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported())


def require_native(name: str, precision: str, device: str | torch.device) -> None:
    """Refuse ``precision="bfloat16"`` on a ``device`` without native bfloat16 (:func:`native_bfloat16`), where
    it would run slower than float32; ``name`` is the argument or field the one-line message names (the
    predictor's ``precision``, training's ``TrainConfig.precision``)."""
    if precision == "bfloat16" and not native_bfloat16(torch.device(device)):
        raise ValueError(f"{name} = 'bfloat16': device {str(device)!r} has no native bfloat16 arithmetic "
                         "(a CPU needs AVX512-BF16 or AMX), where it would run slower than 'float32'; "
                         "use 'float32'")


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
    precision : {"float32", "bfloat16"}
        ``"float32"`` (default): the network as trained. ``"bfloat16"``: the forward pass under
        :func:`torch.autocast` in bfloat16 (convolutions, attention and linear layers; the weights stay
        float32), for speed on a device with native bfloat16 (:func:`native_bfloat16`; elsewhere it raises
        ``ValueError``). bfloat16 keeps 8 significant bits, so the network's outputs move by up to ~0.1 px
        on faint spots and by far less on bright ones; what that costs in RMSE and gains in time is
        measured in docs/network.md ("Inference").

    Notes
    -----
    The network runs in eval mode under :func:`torch.no_grad`, in float32 unless ``precision`` says
    otherwise; the returned bias and positions are float64, and the subtraction ``cog - bias`` is done in
    float64 so that frame coordinates of order 1e3 px keep their 1e-10 px resolution.
    """

    def __init__(self, checkpoint: str | Path, device: str = "cpu", batch_size: int = 1024,
                 precision: str = "float32") -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size = {batch_size}: must be >= 1")
        if precision not in PRECISIONS:
            raise ValueError(f"precision = {precision!r}: must be one of {', '.join(PRECISIONS)}")
        if device.startswith("cuda") and not torch.cuda.is_available():
            raise ValueError(f"device = {device!r}: CUDA is not available on this machine; use 'cpu'")
        require_native("precision", precision, device)
        #: Arithmetic of the forward pass (:data:`PRECISIONS`).
        self.precision = precision
        state = load_checkpoint(checkpoint)
        self.checkpoint = Path(checkpoint)
        self.device = torch.device(device)
        self.batch_size = batch_size
        self.model = model_from_checkpoint(state).to(self.device).eval()
        if self.device.type == "cpu":
            # oneDNN's convolutions run faster on the channels-last layout; the outputs differ from the default
            # layout's by float32 summation order only (docs/network.md gives the evaluation's rates).
            self.model = self.model.to(memory_format=torch.channels_last)
        self.condition = self.model.config.condition
        self.design: str = self.model.config.design
        #: Training range of the robust design's condition (``None`` for the paper design).
        self.input_range: dict | None = state.get("input_range")
        optics = state.get("optics") or {}
        self.pixels_per_lambda_f_over_d: float = float(optics.get("pixels_per_lambda_f_over_d", 1.5))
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
        if self.design != "paper":
            raise ValueError(f"checkpoint {str(self.checkpoint)!r}: a {self.design!r} network predicts positions, "
                             "not a CoG bias; use NetPredictor.predict")
        return batched(self._run, windows, priors, self.batch_size, 2)

    def _run(self, first: np.ndarray, second: np.ndarray) -> np.ndarray:
        w = torch.as_tensor(first, device=self.device)
        s = torch.as_tensor(second, device=self.device)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.precision == "bfloat16"):
            out = self.model(w, s)
        return out.to(torch.float64).cpu().numpy()

    def __call__(self, windows: np.ndarray, priors: np.ndarray, cog_xy: np.ndarray) -> np.ndarray:
        """Corrected positions ``cog_xy - bias`` (B, 2) float64, (x, y) in the frame of ``cog_xy`` (window or
        frame pixels: the bias is a displacement)."""
        cog_xy = np.asarray(cog_xy, dtype=np.float64)
        if cog_xy.shape != (np.shape(windows)[0], 2):
            raise ValueError(f"cog_xy shape {cog_xy.shape}: expected ({np.shape(windows)[0]}, 2)")
        return cog_xy - self.predict_bias(windows, priors)

    @torch.no_grad()
    def forward_prepared(self, windows: np.ndarray, condition: np.ndarray) -> np.ndarray:
        """``(B, 4)`` float64 raw output of a robust network on prepared inputs (``estimator.net.inputs``)."""
        return batched(self._run, windows, condition, self.batch_size, 4)

    def predict(self, windows: Any, priors: Any, azimuth_rad: Any = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Window-pixel positions, sigma and flags of a robust network (:func:`robust_positions`)."""
        if self.design != "robust":
            raise ValueError(f"checkpoint {str(self.checkpoint)!r}: predict needs a robust network; this one is "
                             f"{self.design!r} (use predict_bias)")
        return robust_positions(windows, priors, azimuth_rad, self.pixels_per_lambda_f_over_d, self.input_range,
                                self.forward_prepared, start_input=self.model.config.start_input)


def robust_positions(windows: Any, priors: Any, azimuth_rad: Any, pixels_per_lambda_f_over_d: float,
                     input_range: dict | None, forward: Any,
                     start_input: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions of a robust network (module ``estimator.net.inputs``), for PyTorch and onnxruntime alike.

    Parameters
    ----------
    windows : array_like
        ``(B, 32, 32)`` photo-electrons, finite.
    priors : array_like
        ``(B, 5)`` Seidel priors in radians in the frame at ``azimuth_rad``, finite.
    azimuth_rad : float or array_like or None
        Scalar or ``(B,)`` azimuth of the priors' frame, any finite angle (None: 0).
    pixels_per_lambda_f_over_d : float
        ``p`` of the training set (the tilt's shift is ``p / pi`` px per radian).
    input_range : dict or None
        The training range of the condition (``OUT_OF_RANGE``).
    forward : callable
        ``forward(windows, condition) -> (B, 4)`` float64: the network on prepared inputs.
    start_input : bool
        The network takes the start features (``NetConfig.start_input``).

    Returns
    -------
    xy : ``(B, 2)`` float64 window px ``start + offset - tilt`` (the exact window centre for a constant
        window).
    sigma_xy : ``(B, 2)`` float64 px, the network's one-sigma per axis (inf for a constant window).
    flags : ``(B,)`` uint8 ``NO_SIGNAL`` (no pixel above the start's threshold), ``OUT_OF_RANGE``.

    Notes
    -----
    A window with no pixel above the start's threshold (a spot at a peak SNR of 2-3) is flagged
    ``NO_SIGNAL`` but keeps the network's position and sigma, as the MLE keeps a weakly significant fit:
    its start is the window centre and its start features are 0, which is how such windows were labelled
    in training (``estimator.net.data``), so the network locates the spot from the window itself (what
    that gains on the faint test spots: docs/network.md). Only a constant window, where there is nothing
    to locate, returns the window centre with an infinite sigma.
    """
    from estimator.base import Flag, validate_azimuth, window_centre
    from estimator.classic import flat_flags
    from estimator.net.inputs import prepare

    windows, priors = check_inputs(windows, priors)
    phi = validate_azimuth(azimuth_rad, windows.shape[0])
    inputs = prepare(windows.astype(np.float64), priors, phi, pixels_per_lambda_f_over_d, start_input)
    raw = np.asarray(forward(inputs.windows, inputs.condition), dtype=np.float64)
    xy = inputs.start_xy + raw[:, :2] - inputs.tilt_xy
    sigma = np.exp(np.clip(raw[:, 2:], np.log(1e-5), np.log(1e2)))
    flags = inputs.flags.copy()
    flags[out_of_range(inputs.condition, input_range)] |= np.uint8(Flag.OUT_OF_RANGE)
    flat = flat_flags(windows) != 0
    flags[flat] |= np.uint8(Flag.NO_SIGNAL)
    xy[flat] = window_centre(windows.shape)
    sigma[flat] = np.inf
    return xy, sigma, flags
