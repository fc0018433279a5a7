"""Size of the network: parameters, multiply-adds and FLOPs per forward pass.

FLOPs are counted by :class:`torch.utils.flop_counter.FlopCounterMode`, which counts 2 FLOPs per
multiply-add of every convolution and matrix product (bias additions, activations, softmax and layer norms
are not counted, as in the usual profilers). PyTorch's CPU attention kernel
(``aten._scaled_dot_product_flash_attention_for_cpu``) has no formula in the counter; it is added here
with the counter's own formula for the other attention kernels, so that the count does not depend on the
device. Multiply-adds are FLOPs / 2.

The paper's "0.115 GFLOPs per forward pass" is matched by the FLOPs reading (2 per multiply-add): the
default network has 0.117 GFLOPs = 58.4 M multiply-adds for one window.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode, sdpa_flop_count

from estimator.net.model import N_SEIDEL, WINDOW_PX

PAPER_PARAMETERS = 2.27e6
PAPER_GFLOPS = 0.115


@dataclass(frozen=True)
class ModelSize:
    """Parameter count and cost of one forward pass of one window.

    Attributes
    ----------
    parameters : int
        Trainable parameters.
    flops : int
        FLOPs per window, 2 per multiply-add (the reading that matches the paper's 0.115 G).
    multiply_adds : int
        Multiply-adds (MACs) per window, ``flops // 2``.
    """

    parameters: int
    flops: int
    multiply_adds: int

    def summary(self) -> str:
        return (
            f"parameters      {self.parameters:>12,d}  ({self.parameters / 1e6:.3f} M; paper {PAPER_PARAMETERS / 1e6:.2f} M)\n"
            f"FLOPs           {self.flops:>12,d}  ({self.flops / 1e9:.4f} G per window, 2 per multiply-add; "
            f"paper {PAPER_GFLOPS} G)\n"
            f"multiply-adds   {self.multiply_adds:>12,d}  ({self.multiply_adds / 1e9:.4f} G per window)"
        )


def _cpu_attention_flops(query_shape, key_shape, value_shape, *args, out_shape=None, **kwargs) -> int:
    return sdpa_flop_count(query_shape, key_shape, value_shape)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters of ``model``."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def count_flops(model: nn.Module, batch: int = 1) -> int:
    """FLOPs (2 per multiply-add) of one forward pass of ``batch`` windows, counted on the CPU.

    The model is run in eval mode with gradients enabled (which keeps PyTorch's fused inference path of
    the transformer layer, invisible to the counter, out of the way) and restored to its previous mode.
    """
    if batch < 1:
        raise ValueError(f"batch = {batch}: must be >= 1")
    param = next(model.parameters())
    windows = torch.ones(batch, WINDOW_PX, WINDOW_PX, device=param.device)
    seidel = torch.zeros(batch, N_SEIDEL, device=param.device)
    counter = FlopCounterMode(
        display=False,
        custom_mapping={torch.ops.aten._scaled_dot_product_flash_attention_for_cpu: _cpu_attention_flops},
    )
    was_training = model.training
    model.eval()
    try:
        with torch.enable_grad(), counter:
            model(windows, seidel)
    finally:
        model.train(was_training)
    return int(counter.get_total_flops())


def model_size(model: nn.Module) -> ModelSize:
    """Parameters, FLOPs and multiply-adds of one forward pass of one window."""
    flops = count_flops(model, batch=1)
    return ModelSize(parameters=count_parameters(model), flops=flops, multiply_adds=flops // 2)
