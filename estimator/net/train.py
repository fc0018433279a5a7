"""Training of the aberration-conditioned network (paper Section 2.4, Table 1), bounded for a CPU.

What follows the paper: MSE loss on the bias (eq. 5), AdamW (0.9, 0.999), weight decay 1e-4, batch 128,
cosine annealing, early stopping on the validation RMSE, and dynamic Gaussian noise on the Seidel
condition, ``S -> S (1 + gamma eps)`` with ``eps ~ N(0, 1)`` drawn afresh for every sample and every
step, ``gamma = 0.05``: the same parametrisation as the paper's prior perturbation (eq. 8), where
"10 % prior error" is ``gamma = 0.1``.

What differs, so that a run converges on two CPU cores in a bounded time: a linear warm-up over
``warmup_epochs`` to a higher peak learning rate (default 5e-4, the paper: 1e-4), then a cosine decay to
``final_lr`` over the remaining steps (stepped per batch rather than per epoch); tens of epochs and a
patience of a few epochs (the paper: 5000 and 200); an optional wall-time budget.

Fine-tuning: with ``init_checkpoint`` a new run starts from that checkpoint's weights and input
normalisation (not refitted on the new data), with a fresh optimizer, schedule and early-stopping state;
the checkpoint's sha256 is recorded as ``init_sha256`` in the run's configuration (every checkpoint and
the log's start record), with the validation RMSE of the initial weights (``init_val_rmse_px``).

Randomness: model initialisation and dropout use the global torch generator inside
:func:`torch.random.fork_rng`, seeded from ``seed`` and saved in every checkpoint; shuffling and the
condition noise use their own :class:`torch.Generator`. A run resumed from ``last.pt`` on the same
device and thread count therefore continues bit-exactly.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import torch

from estimator.net.checkpoint import CHECKPOINT_FORMAT, load_checkpoint, save_checkpoint
from estimator.net.data import (
    SpotTensors,
    dataset_config,
    fit_normalisation,
    fit_robust_normalisation,
    input_range,
    load_robust_split,
    load_split,
    manifest_hash,
)
from estimator.net.model import (
    N_ABERRATION,
    N_CONDITION_ROBUST,
    N_START,
    START_SCALE_PX,
    WINDOW_PX,
    AberrationConditionedNet,
    NetConfig,
    Normalisation,
)
from estimator.net.predict import PRECISIONS, require_native
from estimator.net.size import count_parameters
from simulator import validate
from simulator.io.atomic import save_figure

LAST, BEST, LOG, CURVES = "last.pt", "best.pt", "train_log.jsonl", "curves.png"

DROPOUT_FIELDS = ("conv_dropout", "attention_dropout", "head_dropout")
"""``NetConfig`` fields that hold no weights: a fine-tuning run (``--init``) may set them differently from
its checkpoint (``--no-dropout``); every other field must match."""

# Fields that may change when a run is resumed; everything else comes from the checkpoint.
RUNTIME_FIELDS = ("device", "threads", "max_minutes", "progress")


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on. Learning rates are per optimizer step; epochs are passes
    over the (possibly limited) training split."""

    data_dir: str
    out_dir: str
    net: NetConfig = field(default_factory=NetConfig)
    epochs: int = 20
    batch_size: int = 128
    lr: float = 5e-4
    final_lr: float = 1e-6
    warmup_epochs: float = 1.0
    weight_decay: float = 1e-4
    betas: tuple[float, float] = (0.9, 0.999)
    condition_noise: float = 0.05
    patience: int = 5
    seed: int = 0
    limit: int | None = None
    device: str = "cpu"
    threads: int | None = None
    max_minutes: float | None = None
    progress: bool = True
    init_checkpoint: str | None = None
    init_sha256: str | None = None
    nll_beta: float = 0.0
    edge_weight: float = 1.0
    """Robust design with ``NetConfig.start_input`` only: the loss weight of the training spots whose robust
    start lies more than ``edge_px`` from the window centre on either axis (1 = every spot alike). The
    weight is a function of the window alone (the start is), not of the label, so for each input the
    minimiser of the weighted NLL is the same as the plain NLL's: it moves the network's capacity towards
    spots near the window's edge, where the shipped network is furthest from the bound, without biasing
    any position. The weights are scaled to a mean of 1 over the training split, so the learning rate keeps
    its meaning; validation (and the choice of ``best.pt``) uses the plain NLL (docs/network.md)."""
    edge_px: float = 6.0
    """Distance (px) of the robust start from the window centre, on either axis, beyond which a training
    spot takes ``edge_weight``."""
    precision: str = "float32"
    """Arithmetic of the training forward pass. ``"float32"`` (default). ``"bfloat16"``: the forward pass
    under :func:`torch.autocast` (convolutions, attention and linear layers in bfloat16, 8 significant bits),
    for speed on a device that computes it natively (:func:`estimator.net.predict.require_native`; refused
    elsewhere, where it is emulated and slower). The weights, the AdamW moments and updates, the loss and
    its reduction stay float32, and validation (and so the choice of ``best.pt``) runs in float32: the
    rounding enters only each step's gradient (its cost in speed and validation NLL, measured against a
    float32 run on the same data and start: docs/network.md, "Training in bfloat16"). The checkpoint is
    float32 and predicts in float32 like any other."""

    def __post_init__(self) -> None:
        validate.integer("TrainConfig.epochs", self.epochs, 1)
        validate.integer("TrainConfig.batch_size", self.batch_size, 1)
        validate.number("TrainConfig.lr", self.lr, 0.0, 1.0, low_open=True, high_open=True)
        validate.number("TrainConfig.final_lr", self.final_lr, 0.0)
        if self.final_lr > self.lr:
            raise validate.fail("TrainConfig.final_lr", f"in [0, lr] (lr = {self.lr!r})", self.final_lr)
        validate.number("TrainConfig.warmup_epochs", self.warmup_epochs, 0.0)
        if self.warmup_epochs > self.epochs:
            raise validate.fail("TrainConfig.warmup_epochs", f"in [0, epochs] (epochs = {self.epochs!r})",
                                self.warmup_epochs)
        validate.number("TrainConfig.weight_decay", self.weight_decay, 0.0)
        betas = validate.array("TrainConfig.betas", self.betas, 0.0, 1.0, high_open=True)
        if betas.shape != (2,):
            raise validate.fail("TrainConfig.betas", "two values in [0, 1)", self.betas)
        object.__setattr__(self, "betas", tuple(float(b) for b in betas))
        validate.number("TrainConfig.condition_noise", self.condition_noise, 0.0, 1.0, high_open=True)
        validate.number("TrainConfig.nll_beta", self.nll_beta, 0.0, 1.0)
        validate.number("TrainConfig.edge_weight", self.edge_weight, 0.0, 100.0, low_open=True)
        validate.number("TrainConfig.edge_px", self.edge_px, 0.0, WINDOW_PX / 2.0, low_open=True, high_open=True)
        if self.edge_weight != 1.0 and not (self.net.design == "robust" and self.net.start_input):
            raise validate.fail("TrainConfig.edge_weight", "1 unless the network is robust with start_input "
                                "(--design robust --start-input)", self.edge_weight)
        validate.choice("TrainConfig.precision", self.precision, PRECISIONS)
        validate.integer("TrainConfig.patience", self.patience, 1)
        for name in ("limit", "threads"):
            if getattr(self, name) is not None:
                validate.integer(f"TrainConfig.{name}", getattr(self, name), 1)
        if self.max_minutes is not None:
            validate.number("TrainConfig.max_minutes", self.max_minutes, 0.0, low_open=True)
        validate.instance("TrainConfig.device", self.device, str)
        if not (self.device == "cpu" or self.device.startswith("cuda")):
            raise validate.fail("TrainConfig.device", "'cpu' or 'cuda[:k]'", self.device)
        if self.init_sha256 is not None and not (
                isinstance(self.init_sha256, str) and len(self.init_sha256) == 64
                and all(c in "0123456789abcdef" for c in self.init_sha256)):
            raise validate.fail("TrainConfig.init_sha256", "64 lower-case hex digits or None", self.init_sha256)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "TrainConfig":
        values = dict(values)
        values["net"] = NetConfig.from_dict(values["net"])
        return cls(**values)


@dataclass(frozen=True)
class TrainResult:
    """Outcome of :func:`train`: the run folder, why it stopped and the best validation RMSE (px)."""

    out_dir: Path
    epochs_done: int
    stop_reason: str
    best_epoch: int
    best_val_rmse_px: float
    wall_s: float
    init_val_rmse_px: float | None = None
    """Validation RMSE of the ``--init`` weights before any step (``None`` without ``--init``)."""
    selection: str = "val_rmse_px"
    """What picks ``best.pt`` and stops early: ``val_rmse_px`` (paper design) or ``val_nll`` (robust)."""
    best_val_score: float | None = None
    init_val_score: float | None = None

    @property
    def improved_on_init(self) -> bool | None:
        """Whether the best epoch beat the initial weights on the selection metric (``None`` without
        ``--init``)."""
        if self.init_val_rmse_px is None:
            return None
        if self.best_val_score is not None and self.init_val_score is not None:
            return self.best_val_score < self.init_val_score
        return self.best_val_rmse_px < self.init_val_rmse_px


def lr_factor(step: int, warmup_steps: int, total_steps: int, final_ratio: float) -> float:
    """Learning-rate multiplier: linear warm-up from 0 to 1 over ``warmup_steps``, then half a cosine
    from 1 to ``final_ratio`` at ``total_steps``."""
    if step < warmup_steps:
        return (step + 1) / warmup_steps
    progress = min(1.0, (step - warmup_steps) / max(1, total_steps - warmup_steps))
    return final_ratio + (1.0 - final_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress))


def perturb_condition(seidel: torch.Tensor, gamma: float, generator: torch.Generator,
                      columns: int | None = None) -> torch.Tensor:
    """Dynamic condition noise ``S (1 + gamma eps)``, ``eps ~ N(0, 1)`` per coefficient (paper eq. 8 form).

    ``columns`` limits the noise to the first ``columns`` entries (the robust design's six aberration
    components; its level features are measured from the window, not given by a calibration)."""
    if gamma == 0.0:
        return seidel
    eps = torch.randn(seidel.shape, generator=generator, device=generator.device, dtype=seidel.dtype)
    eps = eps.to(seidel.device)
    if columns is not None:
        eps[:, columns:] = 0.0
    return seidel * (1.0 + gamma * eps)


def gaussian_nll(pred: torch.Tensor, target_px: torch.Tensor, scale_px: torch.Tensor, beta: float = 0.0,
                 weight: torch.Tensor | None = None) -> torch.Tensor:
    """Per-axis Gaussian negative log-likelihood of the robust design's ``(B, 4)`` output (offset px, log
    sigma px), mean over samples of the sum over axes of ``((t - mu) / sigma)^2 / 2 + log(sigma / scale)``.

    Errors count in units of the predicted sigma, so a high-SNR spot whose error should be 0.005 px weighs
    as much as a faint one at 0.5 px (the weighting of RMSE / CRLB). ``beta > 0`` multiplies each term by
    ``sigma^(2 beta)`` (held constant in the gradient; beta-NLL) to lean towards the plain MSE. The log
    sigma is clamped to [1e-5, 1e2] px. ``weight`` (``(B,)``, optional) multiplies each sample's term before
    the mean (:attr:`TrainConfig.edge_weight`)."""
    log_sigma = pred[:, 2:].clamp(math.log(1e-5), math.log(1e2))
    z = (target_px - pred[:, :2]) / torch.exp(log_sigma)
    terms = 0.5 * z.pow(2) + log_sigma - torch.log(scale_px)
    if beta > 0.0:
        terms = terms * torch.exp(2.0 * beta * log_sigma).detach() / scale_px.pow(2 * beta)
    per_sample = terms.sum(dim=1)
    return (per_sample if weight is None else per_sample * weight).mean()


def edge_weights(condition: torch.Tensor, edge_weight: float, edge_px: float) -> torch.Tensor:
    """``(n,)`` float32 loss weights of a robust split with the start features (``condition`` ``(n, 10)``):
    ``edge_weight`` where the start lies more than ``edge_px`` from the window centre on either axis, 1
    elsewhere, scaled to a mean of 1 (:attr:`TrainConfig.edge_weight`)."""
    weight = torch.where(edge_mask(condition, edge_px), torch.tensor(float(edge_weight)), torch.tensor(1.0))
    return (weight / weight.mean()).to(torch.float32)


def edge_mask(condition: torch.Tensor, edge_px: float) -> torch.Tensor:
    """``(n,)`` bool: the robust start (the start features of ``condition``, ``(n, 10)``) lies more than
    ``edge_px`` from the window centre on either axis."""
    if condition.shape[1] != N_CONDITION_ROBUST + N_START:
        raise ValueError(f"condition: {condition.shape[1]} columns; the edge weight needs the start features "
                         f"({N_CONDITION_ROBUST + N_START})")
    return condition[:, N_CONDITION_ROBUST:].abs().amax(dim=1) * START_SCALE_PX > edge_px


def bias_loss(pred_px: torch.Tensor, bias_px: torch.Tensor, scale_px: torch.Tensor) -> torch.Tensor:
    """Paper eq. 5 in units of ``scale_px``: mean over samples of ``dx^2 + dy^2``."""
    return ((pred_px - bias_px) / scale_px).pow(2).sum(dim=1).mean()


@torch.no_grad()
def validation_metrics(model: AberrationConditionedNet, data: SpotTensors, nll: bool,
                       batch_size: int = 1024) -> tuple[float, float | None]:
    """One eval-mode pass over ``data``: the radial RMSE in pixels, ``sqrt(mean(ex^2 + ey^2))``, of the
    predicted bias (or offset), and with ``nll`` the mean per-spot Gaussian NLL (:func:`gaussian_nll`, beta
    0; the robust design's selection metric, which weighs every spot by its own predicted sigma), else None."""
    was_training = model.training
    model.eval()
    total = torch.zeros((), dtype=torch.float64)
    nll_total = 0.0
    for start in range(0, len(data), batch_size):
        pred = model(data.windows[start : start + batch_size], data.seidel[start : start + batch_size])
        target = data.bias_px[start : start + batch_size]
        total += (pred[:, :2] - target).to(torch.float64).pow(2).sum().cpu()
        if nll:
            nll_total += float(gaussian_nll(pred, target, model.bias_scale_px)) * pred.shape[0]
    model.train(was_training)
    n = max(1, len(data))
    return math.sqrt(float(total) / n), (nll_total / n if nll else None)


def rmse_px(model: AberrationConditionedNet, data: SpotTensors, batch_size: int = 1024) -> float:
    """Radial RMSE in pixels of the predicted bias on ``data`` (:func:`validation_metrics`)."""
    return validation_metrics(model, data, False, batch_size)[0]


def nll_score(model: AberrationConditionedNet, data: SpotTensors, batch_size: int = 1024) -> float:
    """Mean per-spot Gaussian NLL of a robust network on ``data`` (:func:`validation_metrics`)."""
    return validation_metrics(model, data, True, batch_size)[1]


def initial_state(config: TrainConfig) -> tuple[dict[str, Any], TrainConfig]:
    """Load ``config.init_checkpoint``; return it and ``config`` with ``init_sha256`` set to its sha256.

    Raises
    ------
    ValueError
        Naming ``init_checkpoint`` when the file is missing or not a checkpoint, ``init_sha256`` when a
        given digest differs from the file's, ``net`` when the architecture differs from the checkpoint's.
    """
    path = Path(str(config.init_checkpoint))
    if not path.is_file():
        raise ValueError(f"TrainConfig.init_checkpoint = {str(path)!r}: no such file (--init takes a checkpoint "
                         "written by doublespot train, e.g. estimator/net/checkpoints/net.pt)")
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    if config.init_sha256 is not None and config.init_sha256 != digest:
        raise ValueError(f"TrainConfig.init_sha256 = {config.init_sha256!r}: {str(path)!r} has sha256 {digest}")
    try:
        state = load_checkpoint(path)
    except ValueError as error:
        raise ValueError(f"TrainConfig.init_checkpoint: {error}") from error
    net = NetConfig.from_dict(state["net_config"])
    rates = {k: getattr(config.net, k) for k in DROPOUT_FIELDS}
    # A robust network may gain the start input on top of the checkpoint's, and a conditioned robust
    # network may lose its condition token (the ablation fine-tuned from it; see widened_state).
    widen = {"start_input": config.net.start_input} if net.design == "robust" and not net.start_input else {}
    if net.design == "robust" and net.condition and not config.net.condition:
        widen["condition"] = False
    if replace(net, **rates, **widen) != config.net:
        raise ValueError(f"TrainConfig.net = {config.net!r}: the init checkpoint {str(path)!r} holds {net!r} "
                         "(pass --no-condition when it was trained without the condition token; dropout rates "
                         "may differ, --start-input may be added to a robust network and --no-condition may "
                         "drop a robust network's condition token)")
    return state, replace(config, init_sha256=digest)


def _device(name: str) -> torch.device:
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device = {name!r}: CUDA is not available on this machine; use 'cpu'")
    return torch.device(name)


def _write_curves(history: list[dict[str, Any]], path: Path, dropout: bool = True, robust: bool | None = None,
                  nll_beta: float = 0.0, start: tuple[float, float] | None = None, edge_weight: float = 1.0) -> None:
    """Loss and RMSE per epoch. A robust run (epoch records with ``val_nll``) plots its training loss on a
    linear axis (it is negative; the beta-NLL when ``nll_beta > 0`` and the weighted loss when
    ``edge_weight != 1``, :attr:`TrainConfig.edge_weight`, labelled so) with the validation's plain,
    unweighted Gaussian NLL beside it, and the RMSE of the position offset. ``start`` = (validation RMSE,
    validation score) of the checkpoint a ``--init`` run started from (the score is the NLL for a robust
    run), drawn at epoch 0 and joined to the validation curve, so a stage of one epoch shows what it
    changed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = [h["epoch"] + 1 for h in history]
    init_rmse, init_score = start if start is not None else (None, None)
    robust = any("val_nll" in h for h in history) if robust is None else robust
    fig, (ax_loss, ax_rmse) = plt.subplots(1, 2, figsize=(10, 4))
    if robust:
        parts = ([f"beta-NLL, beta {nll_beta:g}"] if nll_beta > 0 else []) + (
            [f"edge weight {edge_weight:g}"] if edge_weight != 1.0 else [])
        train = f"train ({', '.join(parts)})" if parts else "train"
        ax_loss.plot(epochs, [h["train_loss"] for h in history], "o-", label=train)
        if any("val_nll" in h for h in history):
            x0, y0 = ([0], [init_score]) if init_score is not None else ([], [])
            ax_loss.plot(x0 + epochs, y0 + [h.get("val_nll", float("nan")) for h in history], "s-",
                         label="validation (Gaussian NLL)")
            if x0:
                ax_loss.plot(x0, y0, "kD", label="validation, starting checkpoint")
        ax_loss.set(xlabel="epoch", ylabel="loss per spot (both axes)",
                    title="Loss (Gaussian NLL" + (", beta-weighted in training)" if nll_beta > 0 else ")"))
        ax_loss.legend()
    else:
        ax_loss.semilogy(epochs, [h["train_loss"] for h in history], "o-")
        ax_loss.set(xlabel="epoch", ylabel="training loss (MSE / bias_scale^2)", title="Loss (eq. 5)")
    train_label = "train (dropout on)" if dropout else "train"
    ax_rmse.semilogy(epochs, [h["train_rmse_px"] for h in history], "o-", label=train_label)
    x0, y0 = ([0], [init_rmse]) if init_rmse is not None else ([], [])
    ax_rmse.semilogy(x0 + epochs, y0 + [h["val_rmse_px"] for h in history], "s-", label="validation")
    if x0:
        ax_rmse.semilogy(x0, y0, "kD", label="validation, starting checkpoint")
    what = "offset (position)" if robust else "CoG bias"
    ax_rmse.set(xlabel="epoch", ylabel=f"{what} RMSE (px)", title=f"RMSE of the predicted {what}")
    ax_rmse.legend()
    for ax in (ax_loss, ax_rmse):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def _log(path: Path, record: dict[str, Any]) -> None:
    """Append ``record`` as one JSON line to the log at ``path`` and ``fsync`` it.

    Appended in place rather than written through :mod:`simulator.io.atomic`, on purpose: the log is
    append-only (records are added, never changed), so an append cannot damage what is already there, and
    rewriting the whole log through a temporary file after every epoch would cost a copy of everything before
    it.  Each record goes in one ``write`` and is on disk before training goes on; a crash can at worst leave
    the last line incomplete, never lose or alter an earlier record.
    """
    with path.open("a", encoding="utf-8") as f:
        f.write(json.dumps(record) + "\n")
        f.flush()
        os.fsync(f.fileno())


def train(config: TrainConfig, resume: bool = False, overwrite: bool = False) -> TrainResult:
    """Train (or resume) a run in ``config.out_dir``; see the module docstring for the recipe.

    Writes ``last.pt`` after every epoch, ``best.pt`` whenever the validation RMSE improves,
    ``train_log.jsonl`` (one JSON record per event: start/resume with device, torch version, threads
    and config; every epoch; end) and ``curves.png``. With ``resume`` the configuration stored in
    ``last.pt`` is used, except the runtime fields (device, threads, max_minutes, progress) of ``config``.
    The wall-time budget is checked before each epoch after the first of a session, with the last epoch's
    duration, so a run stops at an epoch boundary and remains resumable.

    A folder that already holds a run is refused unless ``resume`` (same data set: the given
    ``data_dir``'s manifest hash must be the checkpoint's) or ``overwrite`` (the old run's files are
    deleted once the data set and any ``init_checkpoint`` have passed their checks);
    :mod:`estimator.net.run_folder`.
    """
    from estimator.net.run_folder import check_run_folder, check_same_data, clear_run
    from simulator.dataset.manifest import verify_dataset

    out_dir = Path(config.out_dir)
    run_files = (LAST, BEST, LOG, CURVES)
    check_run_folder(out_dir, run_files, LAST, resume, overwrite)
    state = None
    if resume:
        state = load_checkpoint(out_dir / LAST)
        check_same_data(manifest_hash(config.data_dir), state["manifest_hash"], config.data_dir, out_dir)
        stored = TrainConfig.from_dict(state["train_config"])
        config = replace(stored, data_dir=config.data_dir, **{name: getattr(config, name) for name in RUNTIME_FIELDS})
    init = None
    if state is None and config.init_checkpoint is not None:
        init, config = initial_state(config)
    device = _device(config.device)
    require_native("TrainConfig.precision", config.precision, device)
    verify_dataset(config.data_dir, ("train", "val"))
    if overwrite:
        clear_run(out_dir, run_files, keep=config.init_checkpoint)
    out_dir.mkdir(parents=True, exist_ok=True)
    previous_threads = torch.get_num_threads()
    if config.threads is not None:
        torch.set_num_threads(config.threads)
    fork_devices = [device.index or 0] if device.type == "cuda" else []
    try:
        with torch.random.fork_rng(devices=fork_devices):
            return _run(config, state, device, out_dir, init)
    finally:
        torch.set_num_threads(previous_threads)


def widened_state(state: dict[str, torch.Tensor], model: torch.nn.Module) -> dict[str, torch.Tensor]:
    """``state`` (an ``--init`` checkpoint's weights) for ``model``, whose level projection may take more
    inputs than the checkpoint's (``NetConfig.start_input`` added to a network without it): the new input
    columns start at 0, so the widened network computes what the checkpoint did until training moves them.
    A ``model`` without the condition token (``--no-condition`` from a conditioned robust network) drops
    the checkpoint's condition projection; every other weight is kept. Any other difference of shape
    raises, naming the tensor."""
    target = model.state_dict()
    out = dict(state)
    if not any(k.startswith("condition_projection.") for k in target):
        out = {k: v for k, v in out.items() if not k.startswith("condition_projection.")}
    key = "level_projection.weight"
    if key in out and key in target and out[key].shape != target[key].shape:
        old, new = out[key], target[key]
        if old.shape[0] != new.shape[0] or old.shape[1] > new.shape[1]:
            raise ValueError(f"--init: {key} has shape {tuple(old.shape)}, the network needs {tuple(new.shape)}")
        widened = torch.zeros_like(new)
        widened[:, :old.shape[1]] = old
        out[key] = widened
    for name, value in out.items():
        if name in target and value.shape != target[name].shape:
            raise ValueError(f"--init: {name} has shape {tuple(value.shape)}, the network needs "
                             f"{tuple(target[name].shape)}")
    return out


def _run(config: TrainConfig, state: dict | None, device: torch.device, out_dir: Path,
         init: dict | None = None) -> TrainResult:
    from tqdm.auto import tqdm

    session_start = time.perf_counter()
    data_hash = manifest_hash(config.data_dir)
    if state is not None and state["manifest_hash"] != data_hash:
        raise ValueError(
            f"data_dir = {config.data_dir!r}: manifest hash {data_hash[:12]} differs from the checkpoint's "
            f"{state['manifest_hash'][:12]}"
        )
    robust = config.net.design == "robust"
    loader = load_robust_split if robust else load_split
    start_kw = {"start_input": config.net.start_input} if robust else {}
    train_set = loader(config.data_dir, "train", config.limit, **start_kw)
    val_set = loader(config.data_dir, "val", config.limit, **start_kw)
    stored = state if state is not None else init
    fit = fit_robust_normalisation if robust else fit_normalisation
    normalisation = Normalisation(**stored["normalisation"]) if stored is not None else fit(train_set)
    extra_state: dict[str, Any] = {}
    if robust:
        extra_state = {
            "input_range": stored["input_range"] if stored is not None and len(
                stored["input_range"]["condition_min"]) == train_set.seidel.shape[1] else input_range(train_set),
            "optics": {"pixels_per_lambda_f_over_d":
                       float(dataset_config(config.data_dir).get("pixels_per_lambda_f_over_d", 1.5))},
        }
    weights = None
    if robust and config.edge_weight != 1.0:
        weights = edge_weights(train_set.seidel, config.edge_weight, config.edge_px).to(device)
    train_set, val_set = train_set.to(device), val_set.to(device)

    torch.manual_seed(config.seed)
    model = AberrationConditionedNet(config.net, normalisation).to(device)
    if device.type == "cpu":
        # oneDNN's convolutions are faster on the channels-last layout (NetPredictor uses it too); the
        # results differ from the default layout's by float32 summation order only.
        model = model.to(memory_format=torch.channels_last)
    if init is not None:
        model.load_state_dict(widened_state(init["model"], model))
    optimizer = torch.optim.AdamW(
        model.parameters(), lr=config.lr, betas=config.betas, weight_decay=config.weight_decay
    )
    steps_per_epoch = math.ceil(len(train_set) / config.batch_size)
    warmup_steps = max(1, round(config.warmup_epochs * steps_per_epoch)) if config.warmup_epochs > 0 else 0
    total_steps = config.epochs * steps_per_epoch
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda step: lr_factor(step, warmup_steps, total_steps, config.final_lr / config.lr)
    )
    shuffle_gen = torch.Generator().manual_seed(config.seed + 1)
    noise_gen = torch.Generator(device=device).manual_seed(config.seed + 2)

    start_epoch, best_rmse, best_epoch, bad_epochs, history, wall_before = 0, math.inf, -1, 0, [], 0.0
    init_val = init_score = None
    selection = "val_nll" if robust else "val_rmse_px"

    def validate_now() -> tuple[float, float]:
        """Validation RMSE and selection score (the NLL for the robust design, else the RMSE), one pass."""
        rmse, nll = validation_metrics(model, val_set, robust)
        return rmse, (nll if robust else rmse)

    best_score = math.inf
    if state is not None:
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        torch.set_rng_state(state["rng"]["torch"])
        if device.type == "cuda" and state["rng"].get("cuda") is not None:
            torch.cuda.set_rng_state(state["rng"]["cuda"], device)
        shuffle_gen.set_state(state["rng"]["shuffle"])
        noise_gen.set_state(state["rng"]["noise"])
        start_epoch = state["epoch"] + 1
        best_rmse, best_epoch, bad_epochs = state["best_val_rmse_px"], state["best_epoch"], state["bad_epochs"]
        best_score = state.get("best_val_score", best_rmse)
        init_score = state.get("init_val_score")
        history, wall_before = list(state["history"]), state["wall_s"]
        init_val = state.get("init_val_rmse_px")

    log_path = out_dir / LOG
    init_record = {}
    if init is not None and state is None:
        init_val, init_score = validate_now()
        init_record = {"init_checkpoint": config.init_checkpoint, "init_sha256": config.init_sha256,
                       "init_val_rmse_px": init_val, "init_val_score": init_score, "selection": selection}
    _log(log_path, {
        "event": "resume" if state is not None else "start",
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "device": str(device),
        "device_name": torch.cuda.get_device_name(device) if device.type == "cuda" else platform.processor()
        or platform.machine(),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "start_epoch": start_epoch,
        "n_train": len(train_set),
        "n_val": len(val_set),
        "parameters": count_parameters(model),
        **({} if weights is None else
           {"edge_fraction": float(edge_mask(train_set.seidel, config.edge_px).float().mean())}),
        "manifest_hash": data_hash,
        "normalisation": normalisation.to_dict(),
        "config": config.to_dict(),
        **init_record,
    })

    stop_reason, last_epoch_s, epoch = "epochs", 0.0, start_epoch - 1
    budget_s = None if config.max_minutes is None else 60.0 * config.max_minutes
    for epoch in range(start_epoch, config.epochs):
        elapsed = time.perf_counter() - session_start
        if budget_s is not None and epoch > start_epoch and elapsed + last_epoch_s > budget_s:
            stop_reason, epoch = "time", epoch - 1
            break
        epoch_start = time.perf_counter()
        model.train()
        order = torch.randperm(len(train_set), generator=shuffle_gen).to(device)
        loss_sum, sq_err_px, seen = 0.0, 0.0, 0
        bar = tqdm(range(steps_per_epoch), desc=f"epoch {epoch + 1}/{config.epochs}", disable=not config.progress,
                   leave=False)
        for step in bar:
            idx = order[step * config.batch_size : (step + 1) * config.batch_size]
            bias = train_set.bias_px[idx]
            condition = perturb_condition(train_set.seidel[idx], config.condition_noise, noise_gen,
                                          N_ABERRATION if robust else None)
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=config.precision == "bfloat16"):
                pred = model(train_set.windows[idx], condition)
            pred = pred.float()
            if robust:
                loss = gaussian_nll(pred, bias, model.bias_scale_px, config.nll_beta,
                                    None if weights is None else weights[idx])
                sq = float(((pred[:, :2].detach() - bias) ** 2).sum(dim=1).mean())
            else:
                loss = bias_loss(pred, bias, model.bias_scale_px)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            scheduler.step()
            n, value = len(idx), float(loss.detach())
            loss_sum += value * n
            sq_err_px += (sq if robust else value * float(model.bias_scale_px) ** 2) * n
            seen += n
            bar.set_postfix(loss=f"{loss_sum / seen:.4g}", val_rmse=f"{history[-1]['val_rmse_px']:.4g}"
                            if history else "-")
        val_rmse, val_score = validate_now()
        last_epoch_s = time.perf_counter() - epoch_start
        record = {
            "event": "epoch",
            "epoch": epoch,
            "train_loss": loss_sum / seen,
            "train_rmse_px": math.sqrt(sq_err_px / seen),
            "val_rmse_px": val_rmse,
            **({"val_nll": val_score} if robust else {}),
            "lr": optimizer.param_groups[0]["lr"],
            "epoch_s": last_epoch_s,
            "wall_s": wall_before + time.perf_counter() - session_start,
        }
        history.append(record)
        improved = val_score < best_score
        if improved:
            best_rmse, best_score, best_epoch, bad_epochs = val_rmse, val_score, epoch, 0
        else:
            bad_epochs += 1
        checkpoint = {
            "format": CHECKPOINT_FORMAT,
            "model": model.state_dict(),
            "net_config": config.net.to_dict(),
            "normalisation": normalisation.to_dict(),
            "train_config": config.to_dict(),
            "manifest_hash": data_hash,
            "epoch": epoch,
            "optimizer": optimizer.state_dict(),
            "scheduler": scheduler.state_dict(),
            "rng": {
                "torch": torch.get_rng_state(),
                "cuda": torch.cuda.get_rng_state(device) if device.type == "cuda" else None,
                "shuffle": shuffle_gen.get_state(),
                "noise": noise_gen.get_state(),
            },
            "best_val_rmse_px": best_rmse,
            "best_val_score": best_score,
            "selection": selection,
            "init_val_score": init_score,
            "best_epoch": best_epoch,
            "bad_epochs": bad_epochs,
            "history": history,
            "wall_s": record["wall_s"],
            "init_val_rmse_px": init_val,
            "torch_version": torch.__version__,
            **extra_state,
        }
        save_checkpoint(checkpoint, out_dir / LAST)
        if improved:
            save_checkpoint(checkpoint, out_dir / BEST)
        _log(log_path, record)
        _write_curves(history, out_dir / CURVES, any(getattr(config.net, k) > 0 for k in DROPOUT_FIELDS), robust,
                      config.nll_beta, None if init_val is None else (init_val, init_score), config.edge_weight)
        if config.progress:
            tqdm.write(f"epoch {epoch + 1}: loss {record['train_loss']:.4g}, val RMSE {val_rmse:.4g} px "
                       f"(best {best_rmse:.4g} at {best_epoch + 1}), {last_epoch_s:.0f} s")
        if bad_epochs >= config.patience:
            stop_reason = "early_stop"
            break

    wall_s = wall_before + time.perf_counter() - session_start
    result = TrainResult(out_dir=out_dir, epochs_done=epoch + 1, stop_reason=stop_reason, best_epoch=best_epoch,
                         best_val_rmse_px=best_rmse, wall_s=wall_s, init_val_rmse_px=init_val,
                         selection=selection, best_val_score=best_score, init_val_score=init_score)
    end = {"event": "end", "reason": stop_reason, "epochs_done": epoch + 1, "best_epoch": best_epoch,
           "best_val_rmse_px": best_rmse, "selection": selection, "best_val_score": best_score, "wall_s": wall_s}
    if init_val is not None:
        end |= {"init_val_rmse_px": init_val, "init_val_score": init_score, "improved_on_init": result.improved_on_init}
    _log(log_path, end)
    return result
