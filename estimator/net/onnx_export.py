"""ONNX deployment of the network: export, onnxruntime inference, parity with PyTorch.

The exported graph is the whole :class:`~estimator.net.model.AberrationConditionedNet` in eval mode,
preprocessing included (peak normalisation, standardisation, Seidel scaling and the output scale are
buffers of the model, so they become constants of the graph):

=========== ============ ========= ===================================================================
name        shape        dtype     meaning
=========== ============ ========= ===================================================================
``windows`` (B, 32, 32)  float32   raw spot windows in photo-electrons, indexed [sample, row, col]
``priors``  (B, 5)       float32   Seidel prior [S1 spherical, S2 coma, S3 astig, S4 defocus, S5 tilt], rad
``bias_px`` (B, 2)       float32   predicted CoG bias (dx, dy) = CoG - truth, px, x = column, y = row
=========== ============ ========= ===================================================================

A robust network (``NetConfig(design="robust")``, the estimator ``net``) is exported without its float64
preprocessing, which runs outside the graph (:mod:`estimator.net.inputs`, shared with PyTorch inference):

============= ============ ========= =================================================================
name          shape        dtype     meaning
============= ============ ========= =================================================================
``windows``   (B, 32, 32)  float32   prepared windows (background-subtracted, divided by the peak)
``condition`` (B, 8)       float32   six window-frame aberration components (rad) and two level features
                                     (B, 10) with the two start features (``NetConfig.start_input``)
``offset``    (B, 4)       float32   offset (dx, dy) px from the robust start, and (log sigma_x, log sigma_y)
============= ============ ========= =================================================================

Its training range and optics travel in the metadata (``input_range``, ``optics``), so
:meth:`OnnxPredictor.predict` gives the same positions, sigma and flags as ``estimator.get("net")``.

``B`` is a dynamic axis. A network trained without the condition token (``net-notoken``) is exported with
the same two inputs; its ``priors`` input is present and unused, so one caller serves both variants.
The opset is :data:`ONNX_OPSET` (17, the first with ``LayerNormalization``), written by PyTorch's
TorchScript-based exporter (``torch.onnx.export(..., dynamo=False)``), which needs only ``onnx``.

The model's description travels in the file's metadata (keys :data:`METADATA_PREFIX` + ``net_config``,
``normalisation``, ``condition``, ``manifest_hash``, ``epoch``, ``torch``, ``opset``), readable with
:attr:`OnnxPredictor.metadata` or any ONNX tool.

float32 is the network's own precision (see the model's notes); positions are formed in float64 outside the
graph (:meth:`OnnxPredictor.__call__`), as in :class:`~estimator.net.predict.NetPredictor`.
"""
from __future__ import annotations

import copy
import io
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from estimator.net.checkpoint import load_checkpoint, model_from_checkpoint
from estimator.net.model import N_SEIDEL, WINDOW_PX, AberrationConditionedNet, condition_width
from estimator.net.predict import batched, check_inputs, robust_positions
from simulator.io.atomic import atomic_write_bytes

__all__ = [
    "ONNX_OPSET", "OPSET_RANGE", "PARITY_ATOL_PX", "PARITY_RTOL", "METADATA_PREFIX",
    "export_onnx", "export_checkpoint", "OnnxPredictor", "torch_bias", "parity", "parity_tolerance_px", "robust_parity",
    "spot_inputs", "random_inputs",
]

ONNX_OPSET = 17
"""Default opset: 17 introduces ``LayerNormalization``, so the transformer's layer norms stay single ops."""

OPSET_RANGE = (17, 20)
"""Opsets accepted by :func:`export_onnx`: from 17 (above) to 20, the TorchScript exporter's newest."""

PARITY_ATOL_PX = 1e-5
PARITY_RTOL = 1e-5
"""Accepted |onnxruntime - PyTorch| on the bias: ``PARITY_ATOL_PX + PARITY_RTOL * max|bias|`` px, with
``max|bias|`` the largest reference bias of the batch compared. Both run the same float32 graph with
different kernels (summation order, fused ops), so they differ by float32 rounding, which scales with the
output: measured ~1e-6 of the largest bias (2e-7 px at 0.24 px, 7e-6 px at 6.5 px; ``docs/deployment.md``),
about 8 float32 epsilons. The bound leaves a factor of 10 or more over that and stays 100 times below the
1e-2 px localisation target for biases up to 10 px, so an export that passes changes no reported figure."""

METADATA_PREFIX = "doublespot."

INPUT_NAMES = ("windows", "priors")
OUTPUT_NAME = "bias_px"
ROBUST_INPUT_NAMES = ("windows", "condition")
ROBUST_OUTPUT_NAME = "offset"


def _io(model: AberrationConditionedNet) -> tuple[tuple[str, str], str, int]:
    """Input names, output name and condition width of ``model``'s design."""
    if model.config.design == "robust":
        return ROBUST_INPUT_NAMES, ROBUST_OUTPUT_NAME, condition_width(model.config)
    return INPUT_NAMES, OUTPUT_NAME, N_SEIDEL


def _check_opset(opset: int) -> int:
    lo, hi = OPSET_RANGE
    if isinstance(opset, bool) or not isinstance(opset, int) or not lo <= opset <= hi:
        raise ValueError(f"opset = {opset!r}: must be an integer in [{lo}, {hi}]")
    return opset


def export_onnx(model: AberrationConditionedNet, path: str | Path, opset: int = ONNX_OPSET,
                metadata: dict[str, Any] | None = None) -> Path:
    """Export ``model`` (a copy, in eval mode) to an ONNX file with a dynamic batch axis.

    Parameters
    ----------
    model : AberrationConditionedNet
        The network; it is copied, so its mode and device are left as they are.
    path : str or Path
        Output ``.onnx`` file, written atomically (:func:`simulator.io.atomic.atomic_write_bytes`).
    opset : int
        ONNX opset in :data:`OPSET_RANGE` (default :data:`ONNX_OPSET`).
    metadata : dict, optional
        Extra entries for the file's metadata (values JSON-encoded unless they are strings), stored under
        :data:`METADATA_PREFIX`.

    Returns
    -------
    Path
        ``path``. The graph's inputs and output are those of the module table; dropout is the identity.
    """
    import onnx
    from onnx import TensorProto, helper

    if not isinstance(model, AberrationConditionedNet):
        raise ValueError(f"model: {type(model).__name__} is not an AberrationConditionedNet")
    opset = _check_opset(opset)
    path = Path(path)
    net = copy.deepcopy(model).to("cpu").eval()
    inputs, output, width = _io(net)
    example = (torch.full((2, WINDOW_PX, WINDOW_PX), 10.0), torch.zeros(2, width))
    buffer = io.BytesIO()
    with warnings.catch_warnings():
        # The model's shape checks become trace constants: right for the fixed 32x32 window; the batch
        # axis is declared dynamic and tested at several sizes. The exporter's deprecation notice is noise.
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", FutureWarning)
        # Gradients stay enabled: under no_grad the transformer layer takes PyTorch's fused inference
        # kernel, which has no ONNX form; the traced graph is the same computation in standard ops.
        with torch.enable_grad():
            torch.onnx.export(
                net, example, buffer, dynamo=False, opset_version=opset,
                input_names=list(inputs), output_names=[output],
                dynamic_axes={inputs[0]: {0: "batch"}, inputs[1]: {0: "batch"}, output: {0: "batch"}},
            )
    proto = onnx.load_model_from_string(buffer.getvalue())
    if inputs[1] not in {i.name for i in proto.graph.input}:
        # The exporter drops an input the graph never reads (net-notoken); restore it, unused.
        proto.graph.input.append(helper.make_tensor_value_info(inputs[1], TensorProto.FLOAT, ["batch", width]))
    docs = {"windows": "raw windows (B, 32, 32), photo-electrons, [sample, row, col]",
            "priors": "Seidel prior (B, 5) rad [S1..S5]" + ("" if net.config.condition else "; unused (net-notoken)"),
            OUTPUT_NAME: "CoG bias (dx, dy) px, x = column, y = row"}
    if inputs == ROBUST_INPUT_NAMES:
        docs = {"windows": "prepared windows (B, 32, 32): (window - border median) / peak above it",
                "condition": f"(B, {condition_width(net.config)}): S1, S2 cos, S2 sin, S3 cos 2, S3 sin 2, S4 "
                             "(rad), log10 peak e-, log10 noise/peak"
                             + (", start x, y offset from the window centre / 4 px" if net.config.start_input else "")
                             + ("" if net.config.condition else "; aberration unused"),
                ROBUST_OUTPUT_NAME: "(B, 4): offset (dx, dy) px from the robust start, log sigma_x, log sigma_y"}
    for value in list(proto.graph.input) + list(proto.graph.output):
        value.doc_string = docs[value.name]
    entries = {"net_config": net.config.to_dict(), "normalisation": net.normalisation.to_dict(),
               "condition": net.config.condition, "torch": torch.__version__, "opset": opset,
               **(metadata or {})}
    helper.set_model_props(proto, {METADATA_PREFIX + key: value if isinstance(value, str) else json.dumps(value)
                                   for key, value in entries.items()})
    proto.doc_string = ("doublespot aberration-conditioned network: " +
                        ("prepared windows + condition -> offset and log sigma (px)" if inputs == ROBUST_INPUT_NAMES
                         else "windows + priors -> CoG bias (px)"))
    onnx.checker.check_model(proto, full_check=True)
    atomic_write_bytes(path, proto.SerializeToString())
    return path


def export_checkpoint(checkpoint: str | Path, path: str | Path, opset: int = ONNX_OPSET) -> Path:
    """Export the network of a ``doublespot train`` checkpoint; the metadata adds its ``manifest_hash``,
    ``epoch`` and ``checkpoint`` (file name)."""
    state = load_checkpoint(checkpoint)
    meta = {"manifest_hash": str(state.get("manifest_hash", "")), "epoch": state.get("epoch"),
            "checkpoint": Path(checkpoint).name}
    for key in ("input_range", "optics"):
        if state.get(key) is not None:
            meta[key] = state[key]
    return export_onnx(model_from_checkpoint(state), path, opset=opset, metadata=meta)


def _session(path: str | Path, threads: int):
    import onnxruntime as ort

    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 0:
        raise ValueError(f"threads = {threads!r}: must be an integer >= 0 (0 = onnxruntime's default)")
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.log_severity_level = 3  # errors only: the optimiser's info lines are not for users
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


class OnnxPredictor:
    """onnxruntime (CPU) inference of an exported network, with the interface of
    :class:`~estimator.net.predict.NetPredictor`.

    Parameters
    ----------
    path : str or Path
        A file written by :func:`export_onnx`.
    threads : int
        onnxruntime intra-op threads (default 1; 0 = onnxruntime's default, one per core); one inter-op
        thread, sequential execution.
    batch_size : int
        Windows per ``run`` call, >= 1.

    Notes
    -----
    Inputs are cast to float32 (the graph's precision); the bias is returned as float64 and
    ``cog - bias`` is formed in float64, so frame coordinates keep full precision.
    """

    def __init__(self, path: str | Path, threads: int = 1, batch_size: int = 1024) -> None:
        if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size = {batch_size!r}: must be an integer >= 1")
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"path = {str(path)!r}: no such file")
        self.path, self.threads, self.batch_size = path, threads, batch_size
        self.session = _session(path, threads)
        names = tuple(i.name for i in self.session.get_inputs())
        if names not in (INPUT_NAMES, ROBUST_INPUT_NAMES):
            raise ValueError(f"path = {str(path)!r}: graph inputs {names}, expected {INPUT_NAMES} or "
                             f"{ROBUST_INPUT_NAMES}")
        self.design = "robust" if names == ROBUST_INPUT_NAMES else "paper"
        meta = self.session.get_modelmeta().custom_metadata_map
        self.metadata: dict[str, str] = {k[len(METADATA_PREFIX):]: v for k, v in meta.items()
                                         if k.startswith(METADATA_PREFIX)}
        self.condition = json.loads(self.metadata.get("condition", "true"))
        self.input_range = json.loads(self.metadata["input_range"]) if "input_range" in self.metadata else None
        optics = json.loads(self.metadata.get("optics", "{}"))
        self.pixels_per_lambda_f_over_d = float(optics.get("pixels_per_lambda_f_over_d", 1.5))
        #: The graph takes the start features (``NetConfig.start_input``, from the ``net_config`` metadata).
        self.start_input = bool(json.loads(self.metadata.get("net_config", "{}")).get("start_input", False))

    def forward_prepared(self, windows: np.ndarray, condition: np.ndarray) -> np.ndarray:
        """``(B, 4)`` float64 raw output of a robust graph on prepared inputs."""
        return batched(lambda w, c: self.session.run([ROBUST_OUTPUT_NAME], {"windows": w, "condition": c})[0],
                       windows, condition, self.batch_size, 4)

    def predict(self, windows: Any, priors: Any, azimuth_rad: Any = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Window-pixel positions, sigma and flags of a robust export, as ``NetPredictor.predict``."""
        if self.design != "robust":
            raise ValueError(f"path = {str(self.path)!r}: predict needs a robust export (use predict_bias)")
        return robust_positions(windows, priors, azimuth_rad, self.pixels_per_lambda_f_over_d, self.input_range,
                                self.forward_prepared, start_input=self.start_input)

    def predict_bias(self, windows: np.ndarray, priors: np.ndarray) -> np.ndarray:
        """Predicted CoG bias (dx, dy), float64 (B, 2) px, for windows (B, 32, 32) in photo-electrons
        ([row, col]) and Seidel priors (B, 5) rad (unused by a ``net-notoken`` export)."""
        windows, priors = check_inputs(windows, priors)
        if self.design != "paper":
            raise ValueError(f"path = {str(self.path)!r}: a robust export predicts positions; use predict")
        return batched(lambda w, p: self.session.run([OUTPUT_NAME], {"windows": w, "priors": p})[0],
                       windows, priors, self.batch_size, 2)

    def __call__(self, windows: np.ndarray, priors: np.ndarray, cog_xy: np.ndarray) -> np.ndarray:
        """Corrected positions ``cog_xy - bias`` (B, 2) float64, (x, y) in the frame of ``cog_xy``."""
        cog_xy = np.asarray(cog_xy, dtype=np.float64)
        if cog_xy.shape != (np.shape(windows)[0], 2):
            raise ValueError(f"cog_xy shape {cog_xy.shape}: expected ({np.shape(windows)[0]}, 2)")
        return cog_xy - self.predict_bias(windows, priors)


@torch.no_grad()
def torch_bias(model: AberrationConditionedNet, windows: np.ndarray, priors: np.ndarray) -> np.ndarray:
    """The PyTorch reference: ``model`` (a copy) in eval mode on the CPU, float32, returned as float64."""
    windows, priors = check_inputs(windows, priors)
    net = copy.deepcopy(model).to("cpu").eval()
    w = torch.as_tensor(windows, dtype=torch.float32)
    s = torch.as_tensor(priors, dtype=torch.float32)
    return net(w, s).to(torch.float64).numpy()


def parity(model: AberrationConditionedNet, predictor: OnnxPredictor, windows: np.ndarray,
           priors: np.ndarray) -> dict[str, float]:
    """Compare onnxruntime with PyTorch eval mode on the same inputs.

    Returns
    -------
    dict
        ``max_abs_diff_px`` (max over windows and both components of |onnx - torch|), ``max_abs_bias_px``
        (largest |bias| of the reference, the scale of the comparison), ``tolerance_px``
        (:func:`parity_tolerance_px` of that scale), ``n`` windows, ``ok`` (difference <= tolerance).
    """
    reference = torch_bias(model, windows, priors)
    diff = float(np.max(np.abs(predictor.predict_bias(windows, priors) - reference)))
    scale = float(np.max(np.abs(reference)))
    tolerance = parity_tolerance_px(scale)
    return {"max_abs_diff_px": diff, "max_abs_bias_px": scale, "tolerance_px": tolerance,
            "n": int(reference.shape[0]), "ok": diff <= tolerance}


def robust_parity(model: AberrationConditionedNet, predictor: OnnxPredictor, windows: np.ndarray,
                  priors: np.ndarray, azimuth_rad: Any = None) -> dict[str, float]:
    """:func:`parity` for a robust network: onnxruntime against PyTorch on the same windows, through the
    same float64 preprocessing; compares the positions (px) and the relative difference of sigma."""
    from estimator.net.inputs import prepare

    windows, priors = check_inputs(windows, priors)
    phi = np.zeros(windows.shape[0]) if azimuth_rad is None else np.broadcast_to(azimuth_rad, (windows.shape[0],))
    p = predictor.pixels_per_lambda_f_over_d
    net = copy.deepcopy(model).to("cpu").eval()

    @torch.no_grad()
    def torch_forward(w: np.ndarray, c: np.ndarray) -> np.ndarray:
        return net(torch.as_tensor(w), torch.as_tensor(c)).to(torch.float64).numpy()

    ref_xy, ref_sigma, _ = robust_positions(windows, priors, phi, p, predictor.input_range, torch_forward,
                                            start_input=net.config.start_input)
    xy, sigma, _ = predictor.predict(windows, priors, phi)
    inputs = prepare(windows.astype(np.float64), priors, phi, p, net.config.start_input)
    scale = float(np.max(np.abs(ref_xy - inputs.start_xy + inputs.tilt_xy)))
    ok = np.isfinite(ref_sigma)
    diff = float(np.max(np.abs(xy - ref_xy)))
    sigma_rel = float(np.max(np.abs(sigma[ok] / ref_sigma[ok] - 1))) if ok.any() else 0.0
    tolerance = parity_tolerance_px(scale)
    return {"max_abs_diff_px": diff, "max_abs_bias_px": scale, "tolerance_px": tolerance,
            "max_rel_diff_sigma": sigma_rel, "n": int(windows.shape[0]),
            "ok": diff <= tolerance and sigma_rel <= 10 * PARITY_RTOL}


def parity_tolerance_px(max_abs_bias_px: float) -> float:
    """The parity bound (px) for a comparison whose largest reference bias is ``max_abs_bias_px``."""
    return PARITY_ATOL_PX + PARITY_RTOL * abs(float(max_abs_bias_px))


def random_inputs(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` unstructured windows (Poisson counts of a per-window level 1..1e4 e-, float32) and priors
    uniform in the data set's range +-4 pi rad (float64): inputs with no spot, for parity only."""
    level = 10.0 ** rng.uniform(0.0, 4.0, size=(n, 1, 1))
    windows = rng.poisson(level * rng.uniform(0.0, 1.0, size=(n, WINDOW_PX, WINDOW_PX))).astype(np.float32)
    return windows, rng.uniform(-4 * np.pi, 4 * np.pi, size=(n, N_SEIDEL))


def spot_inputs(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` realistic windows and their Seidel vectors: the synthetic data set's physics
    (:func:`simulator.dataset.generate.make_samples` with the default ``DatasetConfig``: ``SpotModel``
    1.5 px per lambda f/D, w0/R 0.4, SNR 5-30 dB, Poisson shot and Gaussian read noise), samples 0..n-1 of
    seed ``seed``. Windows float32 photo-electrons, Seidel float64 rad."""
    from simulator.dataset.config import DatasetConfig
    from simulator.dataset.generate import make_samples

    if n < 1:
        raise ValueError(f"n = {n}: must be >= 1")
    samples = make_samples(DatasetConfig(n=max(n, 3), seed=seed), np.arange(n))
    return samples["windows"], samples["seidel"]
