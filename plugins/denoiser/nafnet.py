"""NAFNet denoiser (Sec. 3.2.4): near, far and their log-flattened copies in (12 channels),
denoised near and far out (6), clipped to [0, 1]."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import Tensor

from nfp.learn.features import denoiser_input
from nfp.learn.nets.interfaces import Denoiser
from nfp.learn.nets.nafnet import NAFUNet
from nfp.registry import register


@register("denoiser", "nafnet")
class NAFNetDenoiser(Denoiser):
    """Args: U-Net sizes; ``residual`` adds the network output to the noisy input, so an
    untrained network starts as the identity."""

    def __init__(
        self,
        sizes: Mapping[str, Any] | None = None,
        residual: bool = True,
    ) -> None:
        super().__init__()
        self.net = NAFUNet(12, 6, sizes)
        self.residual = residual

    def forward(self, near: Tensor, far: Tensor) -> tuple[Tensor, Tensor]:
        out = self.net(denoiser_input(near, far))
        if self.residual:
            out = out + torch.cat([near, far], dim=1)
        out = out.clamp(0, 1)
        return out[:, :3], out[:, 3:]

