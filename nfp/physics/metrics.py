"""Evaluation protocol of CONVENTIONS section 6: map RMSE, re-rendering RMSE and LPIPS.

Metric plugins (``plugins/metric/``) wrap these functions. Each metric takes the
estimated and ground-truth SVBRDF of one material (``(1, C, H, W)``) and the material's
index (which seeds the re-rendering configurations, identical for every method), and
returns named values; a value may be ``None`` when it cannot be computed.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import Tensor

from nfp.errors import InputError
from nfp.physics.render import hemisphere_positions, render, to_ldr
from nfp.physics.svbrdf import SVBRDF

log = logging.getLogger("nfp.physics.metrics")
RENDER_DISTANCE = 2.414
RENDER_MAX_POLAR = 60.0
ALEXNET_FILE = "alexnet-owt-7be5be79.pth"  # torchvision's AlexNet weights, as LPIPS uses


def map_rmse(pred: SVBRDF, gt: SVBRDF) -> dict[str, float]:
    """RMSE per map in [0, 1] space: normal as (n + 1) / 2, the others as stored."""
    pairs = {"N": ((pred.n + 1) / 2, (gt.n + 1) / 2), "D": (pred.d, gt.d),
             "R": (pred.r, gt.r), "S": (pred.s, gt.s)}
    return {k: float(torch.sqrt(((a - b) ** 2).mean())) for k, (a, b) in pairs.items()}


def capture_rmse(near: Tensor, far: Tensor, clean_near: Tensor, clean_far: Tensor) -> Tensor:
    """RMSE of a near/far pair ``(B, 3, H, W)`` each to the ideal captures, over both
    images: of the denoiser's output, or of the noisy inputs (what it starts from)."""
    return torch.sqrt((F.mse_loss(near, clean_near) + F.mse_loss(far, clean_far)) / 2)


@dataclass
class RenderConfigs:
    """Seeded light and camera positions for re-rendering, ``(n, 3)`` each."""

    lights: Tensor
    cameras: Tensor


def render_configs(n: int, seed: int, index: int) -> RenderConfigs:
    """The ``n`` configurations of material ``index``: lights and cameras drawn
    independently on the upper hemisphere (polar angle <= 60 deg) at distance 2.414."""
    gen = torch.Generator().manual_seed(seed * 1_000_003 + index)
    return RenderConfigs(hemisphere_positions(n, RENDER_DISTANCE, RENDER_MAX_POLAR, gen),
                         hemisphere_positions(n, RENDER_DISTANCE, RENDER_MAX_POLAR, gen))


def rerender(m: SVBRDF, configs: RenderConfigs, gamma: float = 2.2) -> Tensor:
    """LDR renders (clipped, gamma-encoded) of one material, ``(n, 3, H, W)``."""
    n = len(configs.lights)
    many = SVBRDF(*(t.expand(n, -1, -1, -1) for t in (m.n, m.d, m.r, m.s)))
    dev = m.device
    return to_ldr(render(many, configs.lights.to(dev, m.dtype), configs.cameras.to(dev, m.dtype)),
                  gamma)


def alexnet_weights(explicit: str | Path | None) -> Path | None:
    """The AlexNet weights file: ``explicit`` if given (it must exist), else the torch hub
    cache's copy, else ``None``."""
    if explicit:
        path = Path(explicit).expanduser()
        if not path.is_file():
            raise InputError(path, "metrics.lpips.weights: AlexNet weights file not found")
        return path
    cached = Path(torch.hub.get_dir()) / "checkpoints" / ALEXNET_FILE
    return cached if cached.is_file() else None


def build_lpips(weights: Path) -> torch.nn.Module:
    """LPIPS (AlexNet, v0.1) with the backbone loaded from ``weights``, never downloaded.

    The linear calibration layers ship inside the ``lpips`` package; the backbone is
    torchvision's AlexNet ``features``, which LPIPS splits into ``slice1..5`` keeping the
    layer indices, so ``features.{i}.*`` maps to ``slice{k}.{i}.*``.
    """
    import lpips

    model = lpips.LPIPS(net="alex", pnet_rand=True, verbose=False)
    state = torch.load(weights, map_location="cpu", weights_only=True)
    own = model.net.state_dict()
    index = {k.split(".", 1)[1]: k for k in own}  # "3.weight" -> "slice2.3.weight"
    mapped = {index[k[len("features."):]]: v for k, v in state.items()
              if k.startswith("features.") and k[len("features."):] in index}
    if len(mapped) != len(own):
        raise InputError(weights, f"not torchvision AlexNet weights (matched {len(mapped)} of "
                         f"{len(own)} backbone tensors)")
    model.net.load_state_dict(mapped, strict=True)
    return model.eval()
