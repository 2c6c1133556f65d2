"""Running a :class:`~nfp.learn.model.MaterialModel` on captures of any size.

Up to ``tile`` pixels the model runs on the whole image. Larger captures are split into
overlapping tiles whose outputs are blended with a smooth window (a raised cosine over
the overlap), so no seams show and peak memory is set by the tile, not the image. The
relation map, K_L and the K_theta geometry are computed once on the full-resolution
images: every tile sees the lighting geometry of where it sits on the sample.

Captures larger than the model's training resolution get their maps from the whole
sample resampled to it and to twice it (``detail``, :mod:`nfp.learn.detail`): tiles of
the full-resolution captures each see a part of the sample and guess its levels anew.

``symmetries`` > 1 averages the maps over symmetries of the square (a test-time
ensemble): the flash and the camera sit above the sample's centre, so a mirrored or turned
pair of photos is the photos of the mirrored or turned sample, whose maps are turned back
(normals included) and averaged.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from nfp.errors import ConfigError, InputError, check_choice
from nfp.learn.data import flip_x, rot90
from nfp.learn.detail import (
    DEFAULT_DETAIL,
    DETAILS,
    GUIDE_RADIUS,
    follow_edges,
    level_shapes,
    luminance_guide,
    resample,
    upsampled,
)
from nfp.learn.fill import DEFAULT_FILL, FILLS, fill_clipped
from nfp.learn.nets.interfaces import PredictorInputs
from nfp.learn.uniform import UniformFit, fit_uniform
from nfp.physics.relation import RelationResult
from nfp.physics.render import validate_capture
from nfp.physics.svbrdf import SVBRDF, normalize

if TYPE_CHECKING:  # the model calls estimate (MaterialModel.predict): no import at run time
    from nfp.learn.model import MaterialModel

TILE, OVERLAP = 288, 32  # with the overlap, tiles advance by 256 px
# (mirror left-right first?, quarter turns after) of each ensemble; 4 keeps H x W (no turn
# by 90 degrees), 8 is every symmetry of the square.
SYMMETRIES: dict[int, tuple[tuple[bool, int], ...]] = {
    1: ((False, 0),),
    2: ((False, 0), (True, 0)),
    4: ((False, 0), (True, 0), (False, 2), (True, 2)),
    8: tuple((mirror, k) for k in range(4) for mirror in (False, True)),
}
# The ensemble every entry point runs unless told otherwise (``infer.symmetries``): the
# photos and their mirror image. On the validation set it lowers every map's RMSE and the
# re-rendering error by 0.7-2.6 % (MODEL_CARD.md, session 15) inside the 0.5-s budget at 256 px.
DEFAULT_SYMMETRIES = 2
CLIPPED = 1.0 - 1e-6  # a capture value at least this is at the clip level


def check_captures(near: Any, far: Any) -> tuple[Tensor, Tensor]:
    """The API's near/far captures as float32 tensors ``(B, 3, H, W)`` of one shape.

    float64 / float16 / bfloat16 are converted; anything that would silently give wrong
    maps is refused: not a tensor (numpy arrays, lists), integer or bool values (a clamp
    to [0, 1] would turn 0-255 into {0, 1}), another shape, an empty batch, NaN or inf.

    Raises:
        InputError: saying which input and what is wrong.
    """
    out = []
    for name, t in (("near", near), ("far", far)):
        if not isinstance(t, Tensor):
            raise InputError(None, f"{name} must be a torch.Tensor (B, 3, H, W), got "
                             f"{type(t).__name__} (an (H, W, 3) float array a converts with "
                             "torch.from_numpy(a).permute(2, 0, 1)[None])")
        if not t.is_floating_point():
            raise InputError(None, f"{name} is a {t.dtype} tensor: expected linear float "
                             "values in [0, 1] (an 8-bit photo x decodes as (x / 255) ** 2.2; "
                             "nfp.io.photos.load_photo reads files)")
        if t.dim() != 4 or t.shape[1] != 3:
            raise InputError(None, f"{name} must be (B, 3, H, W), got {tuple(t.shape)}")
        if t.numel() == 0:
            raise InputError(None, f"{name} is empty: shape {tuple(t.shape)}")
        bad = int((~torch.isfinite(t)).sum())
        if bad:
            raise InputError(None, f"{name} has {bad} NaN/inf values")
        out.append(t.float())
    if out[0].shape != out[1].shape:
        raise InputError(None, f"near {tuple(out[0].shape)} and far {tuple(out[1].shape)} "
                         "differ in shape: give as many near as far captures, registered "
                         "onto the same pixel grid")
    return out[0], out[1]


@dataclass
class Estimate:
    """The maps and the intermediate images of one run."""

    svbrdf: SVBRDF
    near: Tensor  # denoised near (B, 3, H, W)
    far: Tensor
    relation: RelationResult
    # the infer.symmetries and infer.fill that made the maps (a re-estimate runs the same)
    symmetries: int = 1
    fill: str = "none"
    # (B, 1, H, W) bool: where infer.fill=clipped filled the maps (both photos clipped) and
    # where it took the diffuse colour from around (the near one clipped); None: no
    # fill was run
    filled: Tensor | None = None
    recoloured: Tensor | None = None
    # infer.fill=uniform: per image, the constant material fitted to its photos (its maps
    # replaced the network's where it explains them, UniformFit.uniform), or None where a
    # photo is not radially uniform or the capture is too small to fit; None: no fit ran
    uniform: tuple[UniformFit | None, ...] | None = None
    # what the far photo was scaled by on its way to the networks: to the exposure ratio
    # and the far height the model was trained for
    far_gain: float = 1.0


def tile_starts(size: int, tile: int, overlap: int) -> list[int]:
    """Start offsets of tiles of ``tile`` px covering ``size`` px with >= ``overlap`` px
    overlap (the last tile ends at the border)."""
    if size <= tile:
        return [0]
    stride = tile - overlap
    count = math.ceil((size - tile) / stride) + 1
    # Spread the tiles evenly so every overlap is at least `overlap` wide.
    return [round(i * (size - tile) / (count - 1)) for i in range(count)]


def blend_window(tile: int, overlap: int, device: torch.device | None = None) -> Tensor:
    """``(tile, tile)`` weights: 1 inside, a raised cosine down to ~0 over ``overlap``."""
    ramp = torch.ones(tile, device=device)
    if overlap > 0:
        t = (torch.arange(overlap, device=device, dtype=torch.float32) + 0.5) / overlap
        edge = 0.5 - 0.5 * torch.cos(math.pi * t)
        ramp[:overlap], ramp[-overlap:] = edge, edge.flip(0)
    return ramp[:, None] * ramp[None, :]


def tiled(fn: Callable[[slice, slice], Tensor], height: int, width: int, tile: int,
          overlap: int) -> Tensor:
    """Blend ``fn(rows, cols) -> (B, C, h, w)`` over overlapping tiles into ``(B, C, H, W)``."""
    if overlap < 0 or overlap * 2 >= tile:
        raise ConfigError(f"infer.overlap must be in [0, tile/2), got {overlap} for tile {tile}")
    out = weight = None
    for top in tile_starts(height, tile, overlap):
        for left in tile_starts(width, tile, overlap):
            rows = slice(top, min(top + tile, height))
            cols = slice(left, min(left + tile, width))
            y = fn(rows, cols)
            if out is None:
                out = y.new_zeros(y.shape[0], y.shape[1], height, width)
                weight = y.new_zeros(1, 1, height, width)
            w = blend_window(tile, overlap, y.device)[: y.shape[-2], : y.shape[-1]] + 1e-4
            out[..., rows, cols] += y * w
            weight[..., rows, cols] += w
    return out.div_(weight)  # in place: at 4096 px each 10-channel copy is 670 MB


def crop_relation(rel: RelationResult, rows: slice, cols: slice) -> RelationResult:
    """The relation result of one tile (per-image K_L stays as it is)."""
    return RelationResult(rel.relation[..., rows, cols], rel.relation_log[..., rows, cols],
                          rel.mask[..., rows, cols], rel.k_l, rel.k_theta[..., rows, cols],
                          rel.gain[..., rows, cols], rel.h_near)


def scaled(image: Tensor, gain: float) -> Tensor:
    """A capture ``(B, C, H, W)`` times ``gain``, clamped to [0, 1]. Values at the clip
    level (1, an 8-bit photo's 255) stay there: scaled down they would pass for measured
    ones, and the over-exposure checks (K_L, M_R) would miss them."""
    if gain == 1.0:
        return image.clamp(0, 1)
    out = (image * gain).clamp_(0, 1)
    return out.masked_fill_((image >= CLIPPED) & (image <= 1), 1.0) if gain < 1 else out


def centre_kl(model: MaterialModel, near: Tensor, far: Tensor, far_gain: float, h_near: float,
              h_far: float, exposure_ratio: float) -> Tensor:
    """K_L ``(B,)`` of the undenoised captures ``(B, 3, H, W)``, as in
    :meth:`MaterialModel.forward`; only the sample's central window is clamped and read."""
    _, _, h, w = near.shape
    window = int(getattr(model.relation, "window", 1))
    sh, sw = min(h, window + 2), min(w, window + 2)
    top, left = (h - sh) // 2, (w - sw) // 2
    rows, cols = slice(top, top + sh), slice(left, left + sw)
    crop = torch.tensor([[top, left, h, w]]).expand(near.shape[0], 4)
    return model.relation.measure_kl(near[..., rows, cols].clamp(0, 1),
                                     scaled(far[..., rows, cols], far_gain),
                                     h_near, h_far, exposure_ratio, crop)


def transform_image(t: Tensor, mirror: bool, k: int) -> Tensor:
    """Mirror ``(B, C, H, W)`` left-right (if asked), then turn it ``k`` quarter turns."""
    t = t.flip(-1) if mirror else t
    return t.rot90(k, dims=(-2, -1)) if k % 4 else t


def untransform_maps(m: SVBRDF, mirror: bool, k: int) -> SVBRDF:
    """Undo :func:`transform_image` on maps (normals turn and mirror with them)."""
    m = rot90(m, -k) if k % 4 else m
    return flip_x(m) if mirror else m


@torch.no_grad()
def estimate(model: MaterialModel, near: Tensor, far: Tensor, h_near: float, h_far: float,
             exposure_ratio: float = 1.0, tile: int = TILE, overlap: int = OVERLAP,
             symmetries: int = DEFAULT_SYMMETRIES, fill: str = DEFAULT_FILL,
             detail: str = DEFAULT_DETAIL) -> Estimate:
    """Maps of registered captures ``(B, 3, H, W)`` (linear, clipped to [0, 1] here): the
    one forward path of inference (:meth:`MaterialModel.predict`, every task, the API).

    Args:
        h_near, h_far: capture distances of these photos. A far photo from another height
            than the model was trained for is scaled to the brightness it would have there
            (the far shot is far-field: its light and view directions barely change; a
            sharp highlight's extent does, and is left as it is).
        exposure_ratio: near exposure / far exposure of these photos. The far photo is
            scaled to the exposure ratio the model was trained with (its
            ``capture.exposure_ratio``): the networks see raw intensities, and a far
            photo auto-exposed 8x brighter than in training otherwise makes the
            roughness error about 5x larger (``benchmarks/capture_gap.py``).
        tile, overlap: tiling of captures larger than ``tile`` px.
        symmetries: 1, 2, 4 or 8: average the maps over that many symmetries of the
            square (:data:`SYMMETRIES`), at that many times the cost. The denoised images
            and the relation map returned are the untransformed run's.
        fill: ``clipped``: the maps where both captures are over-exposed are filled from
            around them, and the diffuse colour where the near one is from around it
            (:mod:`nfp.learn.fill`); ``uniform``: as ``clipped``, then an image whose
            photos a constant material explains gets that constant's maps
            (:mod:`nfp.learn.uniform`); ``none``: the network's maps as they are.
        detail: how captures larger than the model's training resolution get their maps
            (:mod:`nfp.learn.detail`): ``guided`` (the default), ``band``, ``upsample``
            (the network on the whole sample at its training resolution, and for the
            first two at twice it) or ``tiles`` (the network on full-resolution tiles).
            The denoised images and the relation map returned are at full resolution.

    The model is put in eval mode and channels-last memory format (in place); the
    captures are moved to its device.

    Raises:
        InputError: captures :func:`check_captures` refuses.
        ConfigError: distances :func:`nfp.physics.render.validate_capture` refuses, or
            ``symmetries`` not one of 1, 2, 4, 8, ``fill`` not one of :data:`FILLS`, or
            ``detail`` not one of :data:`~nfp.learn.detail.DETAILS`.
    """
    validate_capture(h_near, h_far, ("h_near", "h_far"))
    check_choice("infer.symmetries", symmetries, tuple(SYMMETRIES))
    check_choice("infer.fill", fill, FILLS)
    check_choice("infer.detail", detail, DETAILS)
    device = next(model.parameters(), torch.empty(0)).device
    near, far = (t.to(device) for t in check_captures(near, far))
    model.eval()
    # oneDNN convolutions (depthwise 3x3 above all) run faster in channels-last memory
    # format: task=bench at 256 px on CPU, model=small 0.232 -> 0.163 s, model=paper 1.67 -> 1.22 s.
    model.to(memory_format=torch.channels_last)
    args = (h_near, h_far, exposure_ratio, tile, overlap, symmetries)
    _, _, h, w = near.shape
    if detail == "tiles" or max(h, w) <= model.resolution:
        est = _oriented(model, near, far, *args)
    else:
        est = _detailed(model, near, far, detail, *args)
    est = replace(est, symmetries=symmetries)
    if fill == "none":
        return est
    maps, regions = fill_clipped(est.svbrdf, near, far, model.relation.threshold)
    est = replace(est, svbrdf=maps, fill=fill, filled=regions.highlight,
                  recoloured=regions.near)
    if fill == "uniform":
        est = _uniform(est, near, far, h_near, h_far, exposure_ratio, model.relation.threshold)
    return est


def _oriented(model: MaterialModel, near: Tensor, far: Tensor, h_near: float, h_far: float,
              exposure_ratio: float, tile: int, overlap: int, symmetries: int) -> Estimate:
    """The network's estimate of checked captures at their own resolution (tiled above
    ``tile``), averaged over ``symmetries`` symmetries of the square."""
    (_, _), *others = SYMMETRIES[symmetries]  # the first is the identity
    if not others:
        return _estimate_once(model, near, far, h_near, h_far, exposure_ratio, tile, overlap)
    return _ensemble(model, near, far, h_near, h_far, exposure_ratio, tile, overlap, others)


def _detailed(model: MaterialModel, near: Tensor, far: Tensor, detail: str, h_near: float,
              h_far: float, exposure_ratio: float, tile: int, overlap: int,
              symmetries: int) -> Estimate:
    """:func:`estimate` of captures larger than the model's training resolution, by
    ``detail`` (:mod:`nfp.learn.detail`): the maps from the whole sample's pyramid levels,
    the denoised images and the relation map at full resolution."""
    _, _, h, w = near.shape
    levels = [_oriented(model, resample(near, shape), resample(far, shape), h_near, h_far,
                        exposure_ratio, tile, overlap, symmetries)
              for shape in level_shapes(h, w, model.resolution, detail)]
    maps = upsampled([est.svbrdf for est in levels], (h, w))
    if detail == "guided":  # the window: GUIDE_RADIUS px of the training resolution
        maps = follow_edges(maps, luminance_guide(near),
                            round(GUIDE_RADIUS * max(h, w) / model.resolution))
    finest = levels[-1]
    if finest.near.shape == near.shape:  # under twice the training resolution: run there
        return replace(finest, svbrdf=maps)
    del levels, finest
    dn, df, rel, far_gain = _inputs(model, near, far, h_near, h_far, exposure_ratio, tile,
                                    overlap)
    return Estimate(maps, dn, df, rel, far_gain=far_gain)


def _uniform(est: Estimate, near: Tensor, far: Tensor, h_near: float, h_far: float,
             exposure_ratio: float, threshold: float) -> Estimate:
    """The filled ``est`` with the maps of each image whose captures ``(B, 3, H, W)`` a
    constant material explains replaced by that constant
    (:func:`nfp.learn.uniform.fit_uniform`), and no region reported filled there."""
    fits = tuple(fit_uniform(near, far, h_near, h_far, threshold, exposure_ratio))
    used = [i for i, fit in enumerate(fits) if fit is not None and fit.uniform]
    if not used:
        return replace(est, uniform=fits)
    maps = {k: v.clone() for k, v in est.svbrdf.maps().items()}
    filled, recoloured = est.filled.clone(), est.recoloured.clone()
    _, _, h, w = near.shape
    for i in used:
        for k, v in fits[i].svbrdf(h, w, near.dtype, near.device).maps().items():
            maps[k][i] = v[0]
        filled[i], recoloured[i] = False, False
    return replace(est, svbrdf=SVBRDF.from_maps(maps), uniform=fits, filled=filled,
                   recoloured=recoloured)


def _ensemble(model: MaterialModel, near: Tensor, far: Tensor, h_near: float, h_far: float,
              exposure_ratio: float, tile: int, overlap: int,
              others: tuple[tuple[bool, int], ...]) -> Estimate:
    """:func:`estimate` averaged over the identity and ``others`` (mirror, quarter turns)."""
    # The other symmetries run first and keep only their maps, summed in place; the
    # identity runs last, so its denoised pair and relation map (returned) are not held
    # through the other runs: at 4096 px the ensemble's peak memory is one run's plus
    # one set of maps (about 0.7 GB).
    total: list[Tensor] = []
    for mirror, k in others:
        est = _estimate_once(model, transform_image(near, mirror, k),
                             transform_image(far, mirror, k), h_near, h_far, exposure_ratio,
                             tile, overlap)
        maps = list(untransform_maps(est.svbrdf, mirror, k).maps().values())
        del est
        total = maps if not total else [acc.add_(t) for acc, t in zip(total, maps, strict=True)]
    first = _estimate_once(model, near, far, h_near, h_far, exposure_ratio, tile, overlap)
    n, d, r, s = (acc.add_(t).div_(len(others) + 1)
                  for acc, t in zip(total, first.svbrdf.maps().values(), strict=True))
    return replace(first, svbrdf=SVBRDF(normalize(n), d, r, s))


def _inputs(model: MaterialModel, near: Tensor, far: Tensor, h_near: float, h_far: float,
            exposure_ratio: float, tile: int, overlap: int
            ) -> tuple[Tensor, Tensor, RelationResult, float]:
    """The predictor's inputs of one orientation of checked captures on the model's device:
    the denoised near and far images ``(B, 3, H, W)`` (tiled), the relation and the gain
    the far capture was scaled by."""
    _, _, h, w = near.shape
    trained_ratio = model.exposure_ratio
    trained_far = float(model.capture.get("far", h_far))
    # A far-field photo taken from another height than the model's far shot is, to first
    # order, the one taken there times (trained h_F / h_F)^2: it is brought there and
    # treated as taken there. The light and view directions barely move (cos_F by under
    # 2 % at the corner between heights 6 and 12); a sharp highlight, of a fixed angular
    # size, covers more of the sample from higher up. Held-out files, an ideal far shot
    # at 11 (9) for a model trained at 10: R .0430 (.0363) untold, .0378 (.0386) told,
    # against .0380 (MODEL_CARD.md, session 35).
    far_gain = exposure_ratio / trained_ratio * (h_far / trained_far) ** 2
    h_far = trained_far

    def denoise(rows: slice, cols: slice) -> Tensor:
        return torch.cat(model.denoiser(scaled(near[..., rows, cols], 1.0),
                                        scaled(far[..., rows, cols], far_gain)), 1)

    # Inputs are clamped tile by tile: a clamped full-size copy would cost 400 MB at 4096 px.
    both = tiled(denoise, h, w, tile, overlap).clamp_(0, 1)
    dn, df = both[:, :3], both[:, 3:]
    rgb_max = None
    if model.relation.mask_from == "raw":  # M_R reads only the RGB max: no clamped copies
        rgb_max = (near.amax(1, keepdim=True).clamp_(0, 1),
                   scaled(far.amax(1, keepdim=True), far_gain))
    rel = model.relation(dn, df, h_near, h_far, trained_ratio,
                         k_l=centre_kl(model, near, far, far_gain, h_near, h_far, trained_ratio),
                         raw=rgb_max)
    return dn, df, rel, far_gain


def _estimate_once(model: MaterialModel, near: Tensor, far: Tensor, h_near: float,
                   h_far: float, exposure_ratio: float, tile: int, overlap: int) -> Estimate:
    """:func:`estimate` of one orientation of checked captures on the model's device."""
    _, _, h, w = near.shape
    dn, df, rel, far_gain = _inputs(model, near, far, h_near, h_far, exposure_ratio, tile,
                                    overlap)

    def predict(rows: slice, cols: slice) -> Tensor:
        part = PredictorInputs(dn[..., rows, cols], df[..., rows, cols],
                               scaled(near[..., rows, cols], 1.0),
                               scaled(far[..., rows, cols], far_gain),
                               crop_relation(rel, rows, cols))
        return model.predictor(part)

    out = tiled(predict, h, w, tile, overlap)
    return Estimate(SVBRDF.from_network(out.clamp_(-1, 1), inplace=True), dn, df, rel,
                    far_gain=far_gain)
