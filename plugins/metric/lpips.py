"""LPIPS (AlexNet) between re-renderings, scaled to [-1, 1] (CONVENTIONS section 6).

Needs torchvision's AlexNet weights (``alexnet-owt-7be5be79.pth``) in the torch hub
cache or at ``metrics.lpips.weights=PATH``; without them LPIPS is reported as null and
the run says so once.
"""

from __future__ import annotations

import logging

import torch

from nfp.physics.metrics import ALEXNET_FILE, alexnet_weights, build_lpips, render_configs, rerender
from nfp.physics.svbrdf import SVBRDF
from nfp.registry import register

log = logging.getLogger("nfp.physics.metrics")


@register("metric", "lpips")
class LPIPS:
    """Args: ``weights`` (AlexNet file or null for the hub cache), and the re-rendering
    configurations (``n_views``, ``seed``: the same as ``render_rmse``'s)."""

    def __init__(self, weights: str | None = None, n_views: int = 30, seed: int = 0) -> None:
        self.n_views, self.seed = n_views, seed
        path = alexnet_weights(weights)
        self.model = None if path is None else build_lpips(path)
        if self.model is None:
            hub = torch.hub.get_dir()
            log.warning("LPIPS disabled: no AlexNet weights (put %s in %s/checkpoints or set "
                        "metrics.lpips.weights=PATH); reporting lpips as null", ALEXNET_FILE, hub)

    @torch.no_grad()
    def __call__(self, pred: SVBRDF, gt: SVBRDF, index: int) -> dict[str, float | None]:
        if self.model is None:
            return {"lpips": None}
        configs = render_configs(self.n_views, self.seed, index)
        a, b = rerender(pred, configs), rerender(gt, configs)
        self.model.to(a.device)
        return {"lpips": float(self.model(a * 2 - 1, b * 2 - 1).mean())}
