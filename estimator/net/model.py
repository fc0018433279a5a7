"""The aberration-conditioned CNN-Transformer that regresses the centre-of-gravity bias of a spot window.

Architecture (paper Section 2.3, Table 1), with the sizes chosen so that the network has the paper's
2.27 M parameters and 0.115 GFLOPs per forward pass (FLOPs = 2 x multiply-adds, see ``estimator.net.size``):

1. Preprocessing (buffers, saved with the weights): each window is divided by its peak pixel, then
   standardised by one scalar mean and standard deviation fitted on the training split; the Seidel vector
   is divided by ``seidel_scale_rad`` (4 pi: the data set's range maps to [-1, 1]).
2. CNN backbone: six modules ``Conv2d(3x3) -> PReLU -> Dropout(0.25)``; modules 2, 4 and 6 have stride 2,
   so 32x32 -> 4x4 while the channels grow 64, 64, 128, 128, 160, 160.
3. Tokens: the 160x4x4 feature map becomes 16 spatial tokens of width 160 plus a learned positional
   embedding; the Seidel vector is projected by one linear layer to ONE condition token, prepended.
4. One transformer encoder layer (4 heads, feed-forward width 256, pre-layer-norm).
5. The condition token is dropped; the 16 updated spatial tokens are flattened (2560) into a three-layer
   fully connected head 2560 -> 512 -> 128 -> 2 with PReLU and dropout 0.5.
6. The head's output is multiplied by ``bias_scale_px``: the model returns the CoG bias (dx, dy) in pixels.

With ``condition=False`` (the ablation) there is no condition token and the Seidel vector is ignored.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import nn

from simulator import validate

WINDOW_PX = 32
N_SEIDEL = 5

DESIGNS = ("paper", "robust")
"""``paper``: the paper's eq. 6 network (CoG bias from the peak-normalised window and five Seidel numbers).
``robust``: the position relative to a robust start, conditioned on the window-frame aberration and the
window's signal and noise levels, with a per-axis uncertainty (``estimator.net.inputs``)."""

N_ABERRATION = 6
"""Window-frame aberration components the robust design is conditioned on: S1, S2 cos, S2 sin, S3 cos 2,
S3 sin 2, S4 (the tilt is a pure shift, applied outside the network)."""

N_LEVEL = 2
"""Level features of the robust design: log10 of the spot's peak above background (e-) and log10 of the
border noise over that peak (``estimator.net.inputs``)."""

N_CONDITION_ROBUST = N_ABERRATION + N_LEVEL
"""Condition width of a robust network without the start input (``NetConfig.start_input`` False)."""

N_START = 2
"""Start features of a robust network with ``NetConfig.start_input``: the robust start's offset from the
window centre, ``(x, y)`` in units of :data:`START_SCALE_PX` (``estimator.net.inputs``)."""

START_SCALE_PX = 4.0
"""Scale (px) of the start features: offsets of a few px become O(1) inputs."""


def condition_width(config: "NetConfig") -> int:
    """Width of the condition vector of a network of ``config``: five Seidel numbers (paper design), or six
    aberration components, two level features and, with ``start_input``, two start features (robust)."""
    if config.design != "robust":
        return N_SEIDEL
    return N_CONDITION_ROBUST + (N_START if config.start_input else 0)


@dataclass(frozen=True)
class Normalisation:
    """Input and target scaling, part of the model's preprocessing.

    Parameters
    ----------
    image_mean, image_std : float
        Mean and standard deviation of the peak-normalised window pixels (dimensionless, windows divided by
        their maximum pixel) over the training split.
    seidel_scale_rad : float
        The Seidel vector (rad) is divided by this before the condition projection (default 4 pi).
    bias_scale_px : float
        The head's output is multiplied by this to give the bias in pixels; the training loss is the MSE
        of the bias in units of this scale (the same minimiser as the MSE in pixels, paper eq. 5).
    """

    image_mean: float = 0.0
    image_std: float = 1.0
    seidel_scale_rad: float = 4.0 * math.pi
    bias_scale_px: float = 1.0

    def __post_init__(self) -> None:
        for name in ("image_std", "seidel_scale_rad", "bias_scale_px"):
            validate.number(f"Normalisation.{name}", getattr(self, name), 0.0, low_open=True)
        validate.number("Normalisation.image_mean", self.image_mean)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class NetConfig:
    """Architecture of :class:`AberrationConditionedNet`.

    Defaults reproduce the paper's size (2.27 M parameters, 0.115 GFLOPs). ``conv_strides`` must reduce
    the 32x32 window to a whole number of pixels; the last channel count is the token width and must be
    divisible by ``heads``.
    """

    conv_channels: tuple[int, ...] = (64, 64, 128, 128, 160, 160)
    conv_strides: tuple[int, ...] = (1, 2, 1, 2, 1, 2)
    conv_dropout: float = 0.25
    heads: int = 4
    feedforward: int = 256
    attention_dropout: float = 0.0
    head_widths: tuple[int, ...] = (512, 128)
    head_dropout: float = 0.5
    condition: bool = True
    design: str = "paper"
    start_input: bool = False
    """Robust design only: the start's offset from the window centre is an input (two more level-token
    features), so that the network can undo the start's own scatter (``estimator.net.inputs``)."""

    def __post_init__(self) -> None:
        channels = tuple(validate.integer("NetConfig.conv_channels", c, 1) for c in self.conv_channels)
        strides = tuple(int(validate.choice("NetConfig.conv_strides", s, (1, 2))) for s in self.conv_strides)
        widths = tuple(validate.integer("NetConfig.head_widths", w, 1) for w in self.head_widths)
        object.__setattr__(self, "conv_channels", channels)
        object.__setattr__(self, "conv_strides", strides)
        object.__setattr__(self, "head_widths", widths)
        if len(channels) == 0 or len(channels) != len(strides):
            raise validate.fail("NetConfig.conv_channels", f"non-empty and as long as conv_strides {strides}", channels)
        if WINDOW_PX % math.prod(strides) != 0:
            raise validate.fail("NetConfig.conv_strides", f"strides whose product divides {WINDOW_PX}", strides)
        validate.integer("NetConfig.heads", self.heads, 1)
        if channels[-1] % self.heads != 0:
            raise validate.fail("NetConfig.heads", f"a divisor of the token width {channels[-1]}", self.heads)
        validate.integer("NetConfig.feedforward", self.feedforward, 1)
        validate.choice("NetConfig.design", self.design, DESIGNS)
        validate.flag("NetConfig.start_input", self.start_input)
        if self.start_input and self.design != "robust":
            raise validate.fail("NetConfig.start_input", "false unless design = 'robust'", self.start_input)
        for name in ("conv_dropout", "attention_dropout", "head_dropout"):
            validate.number(f"NetConfig.{name}", getattr(self, name), 0.0, 1.0, high_open=True)

    @property
    def token_grid(self) -> int:
        """Side of the final feature map (pixels of the token grid)."""
        return WINDOW_PX // math.prod(self.conv_strides)

    @property
    def token_width(self) -> int:
        return self.conv_channels[-1]

    def to_dict(self) -> dict:
        """The fields as a dict; ``start_input`` only when set, so that a network without it keeps the
        ``net_config`` of checkpoints written before the field existed."""
        d = asdict(self)
        if not d["start_input"]:
            del d["start_input"]
        return d

    @classmethod
    def from_dict(cls, values: dict) -> "NetConfig":
        return cls(**values)


class ConvModule(nn.Sequential):
    """``Conv2d(3x3, padding 1, stride s) -> PReLU(per channel) -> Dropout(p)``."""

    def __init__(self, in_channels: int, out_channels: int, stride: int, dropout: float) -> None:
        super().__init__(
            nn.Conv2d(in_channels, out_channels, kernel_size=3, stride=stride, padding=1),
            nn.PReLU(out_channels),
            nn.Dropout(dropout),
        )


class AberrationConditionedNet(nn.Module):
    """CNN backbone + condition token + transformer encoder layer + FC head (see the module docstring).

    Parameters
    ----------
    config : NetConfig
        Architecture.
    normalisation : Normalisation, optional
        Preprocessing constants, stored as buffers so that they travel with ``state_dict``.

    Notes
    -----
    Runs in float32: the inputs are photo-electron counts of order 1e0..1e6 reduced to O(1) by the peak
    normalisation, and the output is a bias of a few pixels that needs ~1e-3 px resolution, far above
    float32's relative precision (6e-8). Positions are formed in float64 outside the network
    (``estimator.net.predict``).
    """

    def __init__(self, config: NetConfig = NetConfig(), normalisation: Normalisation = Normalisation()) -> None:
        super().__init__()
        self.config = config
        self.register_buffer("image_mean", torch.tensor(normalisation.image_mean, dtype=torch.float32))
        self.register_buffer("image_std", torch.tensor(normalisation.image_std, dtype=torch.float32))
        self.register_buffer("seidel_scale_rad", torch.tensor(normalisation.seidel_scale_rad, dtype=torch.float32))
        self.register_buffer("bias_scale_px", torch.tensor(normalisation.bias_scale_px, dtype=torch.float32))

        modules, in_channels = [], 1
        for channels, stride in zip(config.conv_channels, config.conv_strides):
            modules.append(ConvModule(in_channels, channels, stride, config.conv_dropout))
            in_channels = channels
        self.backbone = nn.Sequential(*modules)

        width, n_tokens = config.token_width, config.token_grid**2
        self.position = nn.Parameter(torch.zeros(1, n_tokens, width))
        nn.init.trunc_normal_(self.position, std=0.02)
        robust = config.design == "robust"
        n_condition = N_ABERRATION if robust else N_SEIDEL
        self.condition_projection = nn.Linear(n_condition, width) if config.condition else None
        n_level = condition_width(config) - N_ABERRATION
        self.level_projection = nn.Linear(n_level, width) if robust else None
        self.encoder = nn.TransformerEncoderLayer(
            d_model=width,
            nhead=config.heads,
            dim_feedforward=config.feedforward,
            dropout=config.attention_dropout,
            batch_first=True,
            norm_first=True,
        )
        layers, fan_in = [], n_tokens * width
        for hidden in config.head_widths:
            layers += [nn.Linear(fan_in, hidden), nn.PReLU(hidden), nn.Dropout(config.head_dropout)]
            fan_in = hidden
        layers.append(nn.Linear(fan_in, 4 if robust else 2))
        self.head = nn.Sequential(*layers)

    @property
    def normalisation(self) -> Normalisation:
        """The preprocessing constants held in the buffers."""
        return Normalisation(
            image_mean=float(self.image_mean),
            image_std=float(self.image_std),
            seidel_scale_rad=float(self.seidel_scale_rad),
            bias_scale_px=float(self.bias_scale_px),
        )

    def normalise_windows(self, windows: torch.Tensor) -> torch.Tensor:
        """Peak-normalise and standardise windows (B, 32, 32) -> (B, 1, 32, 32) float32."""
        windows = windows.to(torch.float32)
        peak = windows.amax(dim=(-2, -1), keepdim=True).clamp_min(1e-6)
        return ((windows / peak - self.image_mean) / self.image_std).unsqueeze(1)

    def forward(self, windows: torch.Tensor, seidel: torch.Tensor | None = None) -> torch.Tensor:
        """Predict the CoG bias (``design="paper"``) or the offset and its uncertainty (``"robust"``).

        For the robust design ``windows`` are the prepared windows of :func:`estimator.net.inputs.prepare`
        (background-subtracted, divided by the peak) and ``seidel`` its ``(B, 8)`` condition (six
        window-frame aberration components in radians, two level features); the output is ``(B, 4)``:
        the offset ``(dx, dy)`` in px from the robust start to the tilt-free spot position, and
        ``(log sigma_x, log sigma_y)`` with sigma in px. The rest of this docstring is the paper design.

        Parameters
        ----------
        windows : Tensor, shape (B, 32, 32)
            Spot windows in photo-electrons (any positive scale), indexed [row, col].
        seidel : Tensor, shape (B, 5), optional
            Seidel prior in radians [S1 spherical, S2 coma, S3 astigmatism, S4 defocus, S5 tilt]. Required
            when ``config.condition``; ignored otherwise.

        Returns
        -------
        Tensor, shape (B, 2), float32
            Predicted bias (dx, dy) = CoG - truth in pixels, x = column, y = row.
        """
        if windows.ndim != 3 or windows.shape[-2:] != (WINDOW_PX, WINDOW_PX):
            raise ValueError(f"windows shape {tuple(windows.shape)}: expected (B, {WINDOW_PX}, {WINDOW_PX})")
        if self.config.design == "robust":
            return self._forward_robust(windows, seidel)
        features = self.backbone(self.normalise_windows(windows))
        tokens = features.flatten(2).transpose(1, 2) + self.position
        if self.condition_projection is not None:
            if seidel is None or seidel.shape != (windows.shape[0], N_SEIDEL):
                shape = None if seidel is None else tuple(seidel.shape)
                raise ValueError(f"seidel shape {shape}: expected ({windows.shape[0]}, {N_SEIDEL})")
            condition = self.condition_projection(seidel.to(torch.float32) / self.seidel_scale_rad)
            tokens = torch.cat([condition.unsqueeze(1), tokens], dim=1)
            spatial = self.encoder(tokens)[:, 1:]
        else:
            spatial = self.encoder(tokens)
        return self.head(spatial.flatten(1)) * self.bias_scale_px

    def _forward_robust(self, windows: torch.Tensor, condition: torch.Tensor | None) -> torch.Tensor:
        width = condition_width(self.config)
        if condition is None or condition.shape != (windows.shape[0], width):
            shape = None if condition is None else tuple(condition.shape)
            raise ValueError(f"condition shape {shape}: expected ({windows.shape[0]}, {width})")
        x = ((windows.to(torch.float32) - self.image_mean) / self.image_std).unsqueeze(1)
        tokens = self.backbone(x).flatten(2).transpose(1, 2) + self.position
        condition = condition.to(torch.float32)
        extra = [self.level_projection(condition[:, N_ABERRATION:])]
        if self.condition_projection is not None:
            extra.insert(0, self.condition_projection(condition[:, :N_ABERRATION] / self.seidel_scale_rad))
        tokens = torch.cat([t.unsqueeze(1) for t in extra] + [tokens], dim=1)
        spatial = self.encoder(tokens)[:, len(extra):]
        out = self.head(spatial.flatten(1))
        log_scale = torch.log(self.bias_scale_px)
        return torch.cat([out[:, :2] * self.bias_scale_px, out[:, 2:] + log_scale], dim=1)
