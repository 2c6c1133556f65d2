"""Parameter and multiply-accumulate counts of networks."""

from __future__ import annotations

import torch
from torch import nn


def count_parameters(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())


@torch.no_grad()
def count_macs(net: nn.Module, *inputs: torch.Tensor) -> int:
    """Multiply-accumulates of the convolutions in one forward pass on ``inputs``.

    Convolutions dominate NAFNet-style networks; element-wise work, normalisation and the
    attention pooling are not counted (the usual convention of MAC counters).
    """
    total = 0

    def hook(module: nn.Conv2d, _inp: tuple, out: torch.Tensor) -> None:
        nonlocal total
        kh, kw = module.kernel_size
        total += out.numel() * (module.in_channels // module.groups) * kh * kw

    handles = [m.register_forward_hook(hook) for m in net.modules() if isinstance(m, nn.Conv2d)]
    try:
        net(*inputs)
    finally:
        for h in handles:
            h.remove()
    return total
