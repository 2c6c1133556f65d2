"""Maps at a higher resolution than the model was trained at (``infer.detail``).

The networks learn the maps' levels (diffuse, roughness and specular, where the highlight
and the falloff say what they are) from the whole sample at the training resolution.
Run on tiles of a larger capture, each tile sees a fraction of the sample and guesses
its levels anew: at 1024 px the tiled maps were 1.9x (diffuse), 1.8x (roughness) and 3.5x
(specular) the error of the whole-sample estimate upsampled, on 12 procedural validation
materials (MODEL_CARD.md, session 39). So above the trained resolution:

- ``upsample``: the network on the whole sample, resampled to the training resolution;
  the maps upsampled (bilinear).
- ``band``: as ``upsample``, plus the band of detail between the training resolution
  and twice it, from a run at twice the resolution (a two-level Laplacian pyramid: the
  finer run keeps only what the coarser cannot hold).
- ``guided``: ``band``, then the normal and diffuse maps follow the edges of the near
  photo at full resolution (a guided filter, :func:`kornia.filters.guided_blur`, with
  the near photo's gamma-encoded luminance as the guide). The default.
- ``tiles``: the network on overlapping tiles of the full-resolution captures (up to
  session 38's only behaviour; kept for comparison).

The choice and the filter's settings were made on procedural validation materials at
1024 px (``benchmarks/highres.py``).
"""

from __future__ import annotations

import itertools

import torch
import torch.nn.functional as F
from kornia.filters import guided_blur
from torch import Tensor

from nfp.physics.svbrdf import SVBRDF, normalize

DETAILS = ("guided", "band", "upsample", "tiles")
DEFAULT_DETAIL = "guided"
# Guided filter per map: eps in squared guide units (the guide is in [0, 1]); the
# window's radius is GUIDE_RADIUS px of the training resolution, in output pixels (4 px
# at 1024). Chosen on procedural validation materials at 1024 px: eps (1e-4 to 1e-2) and
# the radius (1, 2 or 4 such px) on 12, the radius again on 36, where 1 was better than
# 2 on every figure (N .0376 / .0382, re-rendering .0505 / .0524, ideal inputs) and 4
# worse than upsampling. Normals are best at eps 1e-4, diffuse at 1e-2; roughness got
# worse at every setting tried and specular moved under 1 %, so neither is filtered.
GUIDE_EPS = {"normal": 1e-4, "diffuse": 1e-2}
GUIDE_RADIUS = 1


def level_shapes(height: int, width: int, base: int, detail: str) -> list[tuple[int, int]]:
    """``(h, w)`` of each pyramid level, coarse to fine: the long side at ``base`` (the
    trained resolution) and, for ``band`` and ``guided``, at twice it (at most the
    capture's own)."""
    long = max(height, width)
    sides = [base] if detail == "upsample" else [base, min(2 * base, long)]
    return [(max(1, round(height * s / long)), max(1, round(width * s / long))) for s in sides]


def resample(t: Tensor, shape: tuple[int, int]) -> Tensor:
    """``(B, C, H, W)`` resampled to ``shape``: an area average down, bilinear up (both
    align pixel edges, so a level and its resampling line up)."""
    if tuple(t.shape[-2:]) == tuple(shape):
        return t
    if shape[0] <= t.shape[-2] and shape[1] <= t.shape[-1]:
        return F.interpolate(t, size=shape, mode="area")
    return F.interpolate(t, size=shape, mode="bilinear", align_corners=False)


def fuse_levels(levels: list[Tensor]) -> Tensor:
    """One ``(B, C, h, w)`` image of the finest level's shape from a pyramid of estimates
    ``(B, C, h_l, w_l)``, coarse to fine: the coarsest whole, each finer one only above
    the coarser one's resolution (itself minus its own resampling through the coarser
    shape)."""
    out = levels[0]
    for coarse, fine in itertools.pairwise(levels):
        shape = tuple(fine.shape[-2:])
        lost = resample(resample(fine, tuple(coarse.shape[-2:])), shape)
        out = resample(out, shape) + fine - lost
    return out


def luminance_guide(near: Tensor, gamma: float = 2.2) -> Tensor:
    """The guide of the edge-following step: the near capture's ``(B, 3, H, W)`` channel
    mean, gamma encoded, ``(B, 1, H, W)`` in [0, 1]."""
    return near.mean(1, keepdim=True).clamp(0, 1).pow(1 / gamma)


def follow_edges(maps: SVBRDF, guide: Tensor, radius: int) -> SVBRDF:
    """The normal and diffuse maps ``(B, C, H, W)`` of ``maps`` guided-filtered along the
    edges of ``guide`` ``(B, 1, H, W)`` (:data:`GUIDE_EPS`; window ``2 radius + 1`` px)."""
    size = 2 * max(1, radius) + 1

    def filtered(t: Tensor, eps: float) -> Tensor:
        # one channel at a time: the filter's eight temporaries are a third as large
        # (peak memory at 4096 px); separable box means: the same filter within 4e-6,
        # 3x faster at 2048 px
        return torch.cat([guided_blur(guide, t[:, c:c + 1], size, eps, separable=True)
                          for c in range(t.shape[1])], 1)

    n = normalize(filtered(maps.n, GUIDE_EPS["normal"]))
    d = filtered(maps.d, GUIDE_EPS["diffuse"]).clamp_(0, 1)
    return SVBRDF(n, d, maps.r, maps.s)


def upsampled(levels: list[SVBRDF], shape: tuple[int, int]) -> SVBRDF:
    """The fused pyramid of map estimates (coarse to fine) at ``shape``: normals
    renormalised, the other maps clamped to [0, 1]."""
    fused = resample(fuse_levels([m.to_network() for m in levels]), shape)
    return SVBRDF.from_network(fused, inplace=True)
