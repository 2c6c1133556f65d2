"""Maps where the flash highlight clipped, filled from around it (``infer.fill``).

``clipped`` does two things, each only inside the bounding box of its region. Both regions
are opened by a 3 x 3 square (isolated clipped noise pixels are left alone) and grown by
:data:`GROW` px (the network's answer is off a little past a clipped disc's edge).

- **A highlight clipped in both photos.** Where the near *and* the far capture are
  over-exposed (a smooth finish's flash highlight clips in both shots), neither photo
  holds anything about the material, and around that core the far photo is all
  highlight. The network still answers there, and its answer is a guess: on a constant
  metal it shows as a coloured disc in the specular map, on a smooth bright dielectric as
  a bright disc and a dark ring in the diffuse one (issue 12's constancy criterion). The
  diffuse and specular maps over the whole near-clipped highlight that holds such a core
  are replaced with a pull-push interpolation of the maps around it; the normals and the
  roughness only over the core itself (not grown), as the far photo's highlight around
  it still shows the relief and the lobe's width.
- **A highlight clipped in the near photo only.** There the far shot still constrains the
  maps and the network's estimate is kept: filling every near-clipped highlight cost 2-9 %
  of validation accuracy (MODEL_CARD.md, session 32). But the near photo's colour is gone
  there, and the network loses the diffuse map's colour under the highlight: a grey comes
  back pink-brown inside the disc, a red-brown paint nearly grey. The diffuse map's
  chroma there is pull-pushed in from around the highlight; its level (the mean of its
  channels) stays the network's. Taking the chroma from the far photo instead kept less
  colour: its own highlight whitens it (MODEL_CARD.md, session 33).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from nfp.physics.svbrdf import SVBRDF, normalize

log = logging.getLogger(__name__)

FILLS = ("none", "clipped", "uniform")
# What every entry point does unless told otherwise (``infer.fill``; a test checks they agree).
# ``uniform`` is ``clipped``, then a capture pair a constant material explains is given that
# constant's maps (:mod:`nfp.learn.uniform`).
DEFAULT_FILL = "uniform"
# px: a grey's clipped disc of radius 13 px is tinted out to about 28 px; 2 and 6 px were
# within 0.2 % of each other on validation, and only 6 px fills a dark glossy
# dielectric's disc (d = r = s = 0.1) constant.
GROW = 6
EPS = 1e-4  # the least channel mean a chroma is taken of
# A capture clipped over more than this fraction of the sample is over-exposed as a whole
# (the capture checks say so): a fill from the few pixels left would be a worse guess.
MAX_FRACTION = 0.25


def _morphed(region: Tensor, op: int, size: int) -> Tensor:
    """``region`` ``(B, 1, H, W)`` bool under OpenCV's morphology ``op`` with a square of
    ``size`` px (pixels outside the image do not count): ``(B, 1, H, W)`` bool. OpenCV on
    8-bit masks, as torch's max pooling of one 1024-px channel takes 15 ms a pass."""
    kernel = np.ones((size, size), np.uint8)
    out = [torch.from_numpy(cv2.morphologyEx(r[0].cpu().numpy().astype(np.uint8), op, kernel))
           for r in region]
    return torch.stack(out)[:, None].to(region.device) > 0


def _opened(clipped: Tensor) -> Tensor:
    """``clipped`` ``(B, 1, H, W)`` bool opened by 3 x 3."""
    return _morphed(clipped, cv2.MORPH_OPEN, 3)


def _grown(region: Tensor) -> Tensor:
    """``region`` ``(B, 1, H, W)`` bool grown by :data:`GROW` px."""
    return _morphed(region, cv2.MORPH_DILATE, 2 * GROW + 1)


def _components_holding(mask: Tensor, seed: Tensor) -> Tensor:
    """The 8-connected components of ``mask`` ``(B, 1, H, W)`` bool that hold a pixel of
    ``seed`` (same shape): ``(B, 1, H, W)`` bool."""
    out = torch.zeros_like(mask)
    for i in torch.nonzero(seed.flatten(1).any(1)).flatten().tolist():
        _, labels = cv2.connectedComponents(mask[i, 0].cpu().numpy().astype(np.uint8),
                                            connectivity=8)
        labels = torch.from_numpy(labels).to(mask.device)
        held = labels[seed[i, 0] & mask[i, 0]].unique()
        out[i, 0] = torch.isin(labels, held[held > 0])
    return out


@dataclass
class ClippedRegions:
    """Where :func:`fill_clipped` works, ``(B, 1, H, W)`` bool each.

    Attributes:
        highlight: the near-clipped highlights whose core the far capture clips too,
            opened by 3 x 3 and grown by :data:`GROW` px (the diffuse and specular fill).
        core: where both captures clip, opened by 3 x 3, within ``highlight`` (the
            normals' and roughness' fill).
        near: where the near capture clips, opened by 3 x 3 and grown by :data:`GROW` px
            (the diffuse colour).
    """

    highlight: Tensor
    core: Tensor
    near: Tensor


def clipped_regions(near: Tensor, far: Tensor, threshold: float, warn: bool = False
                    ) -> ClippedRegions:
    """The regions of captures ``(B, 3, H, W)`` (RGB max above ``threshold``), each emptied
    in images where it covers more than :data:`MAX_FRACTION` of the sample (``warn``: log
    those)."""
    near_c = _opened(near.clamp(0, 1).amax(1, keepdim=True) > threshold)
    core = _opened(near_c & (far.clamp(0, 1).amax(1, keepdim=True) > threshold))
    highlight = _limited(_grown(_components_holding(near_c, core)),
                         "both captures: not filled", warn)
    return ClippedRegions(highlight, highlight & core,
                          _limited(_grown(near_c), "the near capture: its diffuse colour not "
                                   "taken from around it", warn))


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


def chroma(x: Tensor) -> Tensor:
    """``x`` ``(B, 3, H, W)`` over the mean of its channels (grey: 1, 1, 1)."""
    return x / x.mean(1, keepdim=True).clamp_min(EPS)


def recolour(d: Tensor, known: Tensor) -> Tensor:
    """Diffuse map ``d`` ``(B, 3, H, W)`` with its chroma where ``known`` ``(B, 1, H, W)`` is
    0 pull-pushed in from the known pixels; the mean of the channels stays the network's,
    and known pixels are returned as they are."""
    hue = chroma(pull_push(chroma(d), known))
    return known * d + (1 - known) * (d.mean(1, keepdim=True) * hue).clamp(0, 1)


def _limited(region: Tensor, what: str, warn: bool) -> Tensor:
    """``region`` ``(B, 1, H, W)`` bool, emptied in images where it covers more than
    :data:`MAX_FRACTION` of the sample (``warn``: log those, ``what`` names the region)."""
    fraction = region.flatten(1).float().mean(1)
    if warn:
        for i in torch.nonzero(fraction > MAX_FRACTION).flatten().tolist():
            log.warning("image %d: %.0f %% of the sample is clipped in %s (over-exposed "
                        "photos)", i, 100 * float(fraction[i]), what)
    return region & (fraction <= MAX_FRACTION).view(-1, 1, 1, 1)


def _box(region: Tensor) -> tuple[slice, slice]:
    """Rows and columns of the bounding box of ``region`` ``(B, 1, H, W)`` (over the batch),
    with a margin of half its size (at least 8 px) on each side."""
    rows, cols = torch.nonzero(region.any(0)[0], as_tuple=True)
    h, w = region.shape[-2:]
    pad_r = max(8, int(rows.max() - rows.min()) // 2)
    pad_c = max(8, int(cols.max() - cols.min()) // 2)
    return (slice(max(0, int(rows.min()) - pad_r), min(h, int(rows.max()) + pad_r + 1)),
            slice(max(0, int(cols.min()) - pad_c), min(w, int(cols.max()) + pad_c + 1)))


def fill_clipped(m: SVBRDF, near: Tensor, far: Tensor, threshold: float
                 ) -> tuple[SVBRDF, ClippedRegions]:
    """``m`` with its maps inside the :func:`clipped_regions` of the captures
    ``(B, 3, H, W)`` filled from around them (:func:`pull_push`: the diffuse and specular
    maps over ``highlight``, the normals and the roughness over ``core``), then its diffuse
    chroma over ``near`` taken from around it (:func:`recolour`); and the regions.

    Only each region's bounding box (:func:`_box`) is worked on: a flash highlight is a
    small part of a large photo.
    """
    regions = clipped_regions(near, far, threshold, warn=True)
    hole, core, tint = regions.highlight, regions.core, regions.near
    if hole.any():
        rows, cols = _box(hole)

        def filled(t: Tensor, region: Tensor) -> Tensor:
            out = t.clone()
            out[..., rows, cols] = pull_push(t[..., rows, cols],
                                             (~region[..., rows, cols]).to(t.dtype))
            return out

        # the normals and the roughness only where both photos clip, not grown: around
        # that core the far photo's highlight still shows the relief and the lobe's width
        # (on the one held-out file with such a core, N 2 % worse when grown by GROW, 0.1 %
        # better when not; on 100 validation materials R 0.1 % better than over the
        # whole highlight)
        m = SVBRDF(normalize(filled(m.n, core)), filled(m.d, hole), filled(m.r, core),
                   filled(m.s, hole))
    if tint.any():
        rows, cols = _box(tint)
        d = m.d.clone()
        d[..., rows, cols] = recolour(m.d[..., rows, cols],
                                      (~tint[..., rows, cols]).to(m.d.dtype))
        m = SVBRDF(m.n, d, m.r, m.s)
    return m, regions
