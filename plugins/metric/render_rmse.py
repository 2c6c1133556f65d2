"""Re-rendering RMSE over seeded random light/view configurations (CONVENTIONS section 6)."""

from __future__ import annotations

import torch

from nfp.physics.metrics import render_configs, rerender
from nfp.physics.svbrdf import SVBRDF
from nfp.registry import register


@register("metric", "render_rmse")
class RenderRMSE:
    """Args: ``n_views`` configurations per material (30 in the protocol), ``seed``."""

    def __init__(self, n_views: int = 30, seed: int = 0) -> None:
        self.n_views, self.seed = n_views, seed

    @torch.no_grad()
    def __call__(self, pred: SVBRDF, gt: SVBRDF, index: int) -> dict[str, float | None]:
        configs = render_configs(self.n_views, self.seed, index)
        a, b = rerender(pred, configs), rerender(gt, configs)
        return {"render_rmse": float(torch.sqrt(((a - b) ** 2).mean()))}
