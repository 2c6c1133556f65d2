"""No hand-held noise: the ideal co-located captures, clipped to [0, 1]."""

from __future__ import annotations

import torch

from nfp.noise import Capture
from nfp.registry import register
from nfp.render import colocated
from nfp.svbrdf import SVBRDF


@register("noise", "none")
class NoNoise:
    """Ideal captures from (0, 0, h_N) and (0, 0, h_F)."""

    def __call__(
        self,
        svbrdf: SVBRDF,
        near: float,
        far: float,
        lamp_intensity: float,
        generator: torch.Generator,
    ) -> Capture:
        b = svbrdf.batch_size
        zeros = torch.zeros(b, dtype=svbrdf.dtype, device=svbrdf.device)
        pos = {}
        for shot, h in (("near", near), ("far", far)):
            pos[shot] = torch.zeros(b, 3, dtype=svbrdf.dtype, device=svbrdf.device)
            pos[shot][:, 2] = h
        return Capture(
            near=colocated(svbrdf, pos["near"], lamp_intensity).clamp(0, 1),
            far=colocated(svbrdf, pos["far"], lamp_intensity).clamp(0, 1),
            near_position=pos["near"], far_position=pos["far"],
            near_sigma=zeros, far_sigma=zeros.clone(),
        )
