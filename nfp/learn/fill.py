"""Maps where both photos clipped: filled from around them (``infer.fill``).

Where the near *and* the far capture are over-exposed (a smooth metal's flash highlight
clips in both shots), neither photo holds anything about the material. The network
still answers there, and its answer is a guess: on a constant metal it shows as a
coloured disc in the specular map (issue 12's constancy criterion). ``clipped`` replaces
the maps inside that region (opened by a 3 x 3 square, so isolated clipped noise pixels
are left alone, then grown by :data:`GROW` px) with a pull-push interpolation of the
maps around it. Where only the near shot clips, the far one still constrains the maps
and the network's estimate is kept: filling there too cost 2-9 % of validation accuracy
(MODEL_CARD.md, session 32).
"""

from __future__ import annotations

import logging

import torch
import torch.nn.functional as F
from torch import Tensor

from nfp.physics.svbrdf import SVBRDF, normalize

log = logging.getLogger(__name__)

FILLS = ("none", "clipped")
# What every entry point does unless told otherwise (``infer.fill``; a test checks they agree).
DEFAULT_FILL = "clipped"
GROW = 2  # px: the network's guess bleeds a little past the clipped disc's edge
# A capture clipped over more than this fraction of the sample is over-exposed as a whole
# (the capture checks say so): a fill from the few pixels left would be a worse guess.
MAX_FRACTION = 0.25


def both_clipped(near: Tensor, far: Tensor, threshold: float) -> Tensor:
    """Where both captures ``(B, 3, H, W)`` are over-exposed (RGB max above ``threshold``
    in each), opened by 3 x 3 and grown by :data:`GROW` px: ``(B, 1, H, W)`` bool."""
    clipped = ((near.amax(1, keepdim=True) > threshold)
               & (far.amax(1, keepdim=True) > threshold)).float()
    opened = F.max_pool2d(-F.max_pool2d(-clipped, 3, 1, 1), 3, 1, 1)
    return F.max_pool2d(opened, 2 * GROW + 1, 1, GROW) > 0


def pull_push(x: Tensor, known: Tensor) -> Tensor:
    """``x`` ``(B, C, H, W)`` with the pixels where ``known`` ``(B, 1, H, W)`` is 0 filled
    from those where it is 1: known-weighted means down a 2x pyramid, then each level's
    holes from the bilinearly upsampled coarser one. Known pixels are returned as they
    are; an image with no known pixel is returned unchanged."""
    values, weights = [x * known], [known]
    while min(values[-1].shape[-2:]) > 1:
        values.append(F.avg_pool2d(values[-1], 2, ceil_mode=True))
        weights.append(F.avg_pool2d(weights[-1], 2, ceil_mode=True))
    out = values[-1] / weights[-1].clamp_min(1e-12)
    for v, w in zip(reversed(values[:-1]), reversed(weights[:-1]), strict=True):
        up = F.interpolate(out, size=v.shape[-2:], mode="bilinear", align_corners=False)
        # a coarse pixel partly known is a mean of its known part; below it, trust grows
        # with how much of it is known (the finest level: known pixels exactly)
        trust = w.clamp(0, 1) if w is not weights[0] else (w > 0).to(w)
        out = trust * (v / w.clamp_min(1e-12)) + (1 - trust) * up
    filled = known * x + (1 - known) * out
    none_known = known.flatten(1).amax(1) == 0
    return torch.where(none_known.view(-1, 1, 1, 1), x, filled)


def fill_region(near: Tensor, far: Tensor, threshold: float, warn: bool = False) -> Tensor:
    """The pixels :func:`fill_clipped` fills in captures ``(B, 3, H, W)``: ``(B, 1, H, W)``
    bool, :func:`both_clipped` except in images where it covers more than
    :data:`MAX_FRACTION` of the sample (``warn``: log those)."""
    hole = both_clipped(near.clamp(0, 1), far.clamp(0, 1), threshold)
    fraction = hole.flatten(1).float().mean(1)
    if warn:
        for i in torch.nonzero(fraction > MAX_FRACTION).flatten().tolist():
            log.warning("image %d: %.0f %% of the sample is clipped in both captures: not "
                        "filled (over-exposed photos)", i, 100 * float(fraction[i]))
    return hole & (fraction <= MAX_FRACTION).view(-1, 1, 1, 1)


def fill_clipped(m: SVBRDF, near: Tensor, far: Tensor, threshold: float
                 ) -> tuple[SVBRDF, Tensor]:
    """``m`` with its maps inside :func:`fill_region` of the captures ``(B, 3, H, W)``
    filled from around it (:func:`pull_push`), and that region ``(B, 1, H, W)``.

    Only the region's bounding box, with a margin of half its size on each side, is
    worked on: a flash highlight is a small part of a large photo.
    """
    hole = fill_region(near, far, threshold, warn=True)
    if not hole.any():
        return m, hole
    rows, cols = torch.nonzero(hole.any(0)[0], as_tuple=True)
    h, w = hole.shape[-2:]
    pad_r = max(8, int(rows.max() - rows.min()) // 2)
    pad_c = max(8, int(cols.max() - cols.min()) // 2)
    box = (slice(max(0, int(rows.min()) - pad_r), min(h, int(rows.max()) + pad_r + 1)),
           slice(max(0, int(cols.min()) - pad_c), min(w, int(cols.max()) + pad_c + 1)))
    known = (~hole[..., box[0], box[1]]).to(m.d.dtype)

    def filled(t: Tensor) -> Tensor:
        out = t.clone()
        out[..., box[0], box[1]] = pull_push(t[..., box[0], box[1]], known)
        return out

    return SVBRDF(normalize(filled(m.n)), filled(m.d), filled(m.r), filled(m.s)), hole
