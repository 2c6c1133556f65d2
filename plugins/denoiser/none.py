"""No denoiser: the captures pass through unchanged."""

from __future__ import annotations

from torch import Tensor

from nfp.learn.nets.interfaces import Denoiser
from nfp.registry import register


@register("denoiser", "none")
class NoDenoiser(Denoiser):
    def forward(self, near: Tensor, far: Tensor) -> tuple[Tensor, Tensor]:
        return near, far
