"""Test-time refinement: fit a network's estimate to the photos it was made from.

A *refiner* (plugin kind ``refiner``, config group ``refiner=``) gets the model, the
registered captures, the :class:`CaptureFacts` and the network's
:class:`~nfp.learn.inference.Estimate`, and returns a :class:`Refinement`: refined maps and a
report (data term before and after, iterations, time).

The data term is the capture model of the inputs: the maps are rendered by
:func:`nfp.physics.render.colocated` at the two capture positions, the far render is scaled by
the exposure of the far image, both are clipped to [0, 1] and gamma-encoded, and the L1
distance to the gamma-encoded inputs is taken with a dead zone of half a quantisation
step (an 8-bit file cannot tell values closer than that apart, so a capture rendered
from the start maps costs exactly 0). Pixels over-exposed in the input image and pixels
outside the registration's valid region are left out. The prior is the squared distance
to the network's estimate in network space, with a weight per map.

Maps are optimised in an unconstrained space that keeps them valid (:func:`to_params`):
two normal slopes and the logits of d, r, s.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import torch
import torch.nn.functional as F
from torch import Tensor

from nfp import plugins, registry
from nfp.errors import ConfigError, check_choice
from nfp.physics.render import colocated
from nfp.physics.svbrdf import MAP_NAMES, SVBRDF, normalize

if TYPE_CHECKING:
    from omegaconf import DictConfig

    from nfp.learn.inference import Estimate
    from nfp.learn.model import MaterialModel

NETWORK_SLICES = {"normal": slice(0, 3), "diffuse": slice(3, 6), "roughness": slice(6, 7),
                  "specular": slice(7, 10)}
TARGETS = ("raw", "denoised")
POSITIONS = ("fixed", "free")
POSITION_LR = 0.01  # Adam step of fitted flash/camera offsets (scene units; sigma is 0.2-1)
REPORT_PX = 512  # data terms are reported at most at this size (comparable across refiners)
# The darkest value the data term distinguishes: x^(1/2.2) has an infinite slope at 0.
BLACK = 1e-5


# ---- the unconstrained parametrisation ----------------------------------------------
def logit(x: Tensor, eps: float = 1e-4) -> Tensor:
    """Inverse sigmoid of ``x`` clamped to [eps, 1 - eps]."""
    x = x.clamp(eps, 1 - eps)
    return torch.log(x / (1 - x))


def to_params(m: SVBRDF, eps: float = 1e-4) -> Tensor:
    """Maps -> unconstrained ``(B, 9, H, W)``: normal slopes (n_x, n_y) / n_z and the logits
    of d, r, s (values within ``eps`` of 0 or 1 move to ``eps`` from it)."""
    slopes = m.n[:, :2] / m.n[:, 2:].clamp_min(1e-3)
    return torch.cat([slopes, logit(m.d, eps), logit(m.r, eps), logit(m.s, eps)], dim=1)


def from_params(u: Tensor) -> SVBRDF:
    """Unconstrained ``(B, 9, H, W)`` -> valid maps (unit normals, n_z > 0; values in (0, 1))."""
    slopes = u[:, :2]
    n = normalize(torch.cat([slopes, torch.ones_like(slopes[:, :1])], dim=1))
    return SVBRDF(n, torch.sigmoid(u[:, 2:5]), torch.sigmoid(u[:, 5:6]), torch.sigmoid(u[:, 6:9]))


# ---- what the photos are -------------------------------------------------------------
@dataclass(frozen=True)
class CaptureFacts:
    """How the inputs were captured.

    Attributes:
        h_near, h_far: capture distances of the photos.
        exposure_ratio: near exposure / far exposure of the photos (1 for renders): the
            far photo shows the far render divided by it.
        gamma: encoding gamma of the files.
        bits: quantisation of the files (0: float captures, no dead zone).
        lamp_intensity: E of the flash.
        valid: ``(1, 1, H, W)``, 1 where the registered far photo has data; ``None``:
            everywhere.
        moved: ``(2, 3)`` near/far flash/camera offsets from ``(0, 0, h)`` already known
            (fitted by an earlier refiner of a chain); ``None``: the nominal positions.
    """

    h_near: float
    h_far: float
    exposure_ratio: float = 1.0
    gamma: float = 2.2
    bits: int = 8
    lamp_intensity: float = 16.0
    valid: Tensor | None = None
    moved: Tensor | None = None

    @classmethod
    def from_config(cls, cfg: DictConfig, exposure_ratio: float | None = None) -> CaptureFacts:
        """Facts of a run config's ``capture`` (and ``data.quantize_bits``)."""
        c = cfg.capture
        bits = int(cfg.get("data", {}).get("quantize_bits", 8))
        ratio = float(c.exposure_ratio) if exposure_ratio is None else float(exposure_ratio)
        return cls(float(c.near), float(c.far), ratio, float(c.gamma), bits,
                   float(c.lamp_intensity))


@dataclass
class Targets:
    """The images a data term compares renders with, at one resolution.

    Attributes:
        near, far: linear images ``(B, 3, h, w)``.
        masks: ``(B, 1, h, w)`` per image, 1 = compared.
        far_scale: the far image shows ``far_scale`` x the far render.
        dead_zone: half a quantisation step in gamma-encoded units (0: none).
        crop: ``(B, 4)`` windows of the whole sample (:func:`nfp.physics.render.grid_coords`).
        near_offset, far_offset: gamma-space offsets added to the encoded images
            (:meth:`anchored`); ``None``: none.
    """

    near: Tensor
    far: Tensor
    near_mask: Tensor
    far_mask: Tensor
    far_scale: float
    facts: CaptureFacts
    dead_zone: float
    crop: Tensor | None = None
    near_offset: Tensor | None = None
    far_offset: Tensor | None = None

    @property
    def size(self) -> int:
        return self.near.shape[-1]

    def resized(self, size: int) -> Targets:
        """Area-downsampled images; a coarse pixel is compared only if all of it was."""
        if size == self.size:
            return self

        def area(t: Tensor) -> Tensor:
            return F.interpolate(t, size=(size, size), mode="area")

        return replace(self, near=area(self.near), far=area(self.far),
                       near_mask=(area(self.near_mask) > 0.999).to(self.near.dtype),
                       far_mask=(area(self.far_mask) > 0.999).to(self.near.dtype))

    @torch.no_grad()
    def anchored(self, m0: SVBRDF, size: int) -> Targets:
        """Targets at ``size`` px that the downsampled start ``m0.resize(size)`` matches
        exactly where ``m0`` matches these: each image gets the gamma-space offset
        between rendering the downsampled maps and downsampling the renders, so a coarse
        level fits the photos' residual to the start, not that rendering bias."""
        small, f = self.resized(size), self.facts
        start = m0.resize(size)
        offsets = []
        for h, scale in ((f.h_near, 1.0), (f.h_far, self.far_scale)):
            fine = _encode(banded_render(m0, h, f.lamp_intensity, scale, size), f.gamma)
            coarse = _encode(colocated(start, (0.0, 0.0, h), f.lamp_intensity) * scale, f.gamma)
            offsets.append(coarse - fine)
        return replace(small, near_offset=offsets[0], far_offset=offsets[1])

    def window(self, rows: slice, cols: slice) -> Targets:
        """The targets of one window of the whole-resolution sample."""
        b, _, h, w = self.near.shape
        crop = torch.tensor([[rows.start, cols.start, h, w]]).expand(b, 4)
        return replace(self, near=self.near[..., rows, cols], far=self.far[..., rows, cols],
                       near_mask=self.near_mask[..., rows, cols],
                       far_mask=self.far_mask[..., rows, cols], crop=crop)


def capture_targets(near: Tensor, far: Tensor, est: Estimate, facts: CaptureFacts,
                    trained_ratio: float, target: str = "raw", saturation: float = 0.95
                    ) -> Targets:
    """The data term's targets of captures ``(B, 3, H, W)``.

    Args:
        target: ``raw``: the photos themselves (far at its own exposure, quantised);
            ``denoised``: the model's denoised images (far at the trained exposure ratio,
            float), which also undo a hand-held shot's position offset.
        saturation: an input pixel whose RGB max exceeds this is over-exposed and left out.
    """
    if target == "raw":
        tn, tf = near.clamp(0, 1), far.clamp(0, 1)
        scale, bits = 1.0 / facts.exposure_ratio, facts.bits
    else:
        tn, tf, scale, bits = est.near, est.far, 1.0 / trained_ratio, 0
    valid = torch.ones_like(tn[:, :1]) if facts.valid is None else facts.valid.to(tn)
    masks = [valid * (t.amax(1, keepdim=True) <= saturation).to(tn) for t in (tn, tf)]
    dead = 0.5 / (2**bits - 1) if bits > 0 else 0.0
    return Targets(tn, tf, masks[0], masks[1], scale, facts, dead)


def data_term(m: SVBRDF, t: Targets, moved: Tensor | None = None) -> Tensor:
    """Mean L1 of gamma-encoded clipped renders of ``m`` against the targets, over the
    compared pixels, beyond the dead zone; a scalar.

    Args:
        moved: ``(2, 3)`` offsets of the near and the far flash/camera from their nominal
            positions ``(0, 0, h)`` (a hand-held shot's, :class:`Refiner` ``positions:
            free``); ``None``: the nominal positions.
    """
    f = t.facts
    total = m.n.new_zeros(())
    for k, (obs, h, scale, mask, offset) in enumerate((
            (t.near, f.h_near, 1.0, t.near_mask, t.near_offset),
            (t.far, f.h_far, t.far_scale, t.far_mask, t.far_offset))):
        pos = m.n.new_tensor((0.0, 0.0, h))
        img = colocated(m, pos if moved is None else pos + moved[k], f.lamp_intensity,
                        t.crop) * scale
        diff = _encode(img, f.gamma) - _encode(obs, f.gamma)
        if offset is not None:
            diff = diff - offset
        err = (diff.abs() - t.dead_zone).clamp_min(0)
        total = total + (err * mask).sum() / (3 * mask.sum()).clamp_min(1)
    return total / 2


def _encode(linear: Tensor, gamma: float) -> Tensor:
    """What a file stores: clipped to [0, 1] (``BLACK`` at the bottom), gamma-encoded."""
    return linear.clamp(BLACK, 1) ** (1 / gamma)


@torch.no_grad()
def banded_render(m: SVBRDF, h: float, lamp_intensity: float, scale: float, size: int
                  ) -> Tensor:
    """``clip(scale x render)`` of ``m`` from (0, 0, h), area-downsampled to ``size`` px,
    rendered in bands of rows when the factor is whole (memory of a band, not the image)."""
    b, height, width = m.shape
    factor = height // size
    band = factor * max(1, 256 // factor)
    if factor * size != height or width != height or height <= band:
        img = (colocated(m, (0.0, 0.0, h), lamp_intensity) * scale).clamp(0, 1)
        return F.interpolate(img, size=(size, size), mode="area")
    parts = []
    for top in range(0, height, band):
        rows = slice(top, top + band)
        piece = SVBRDF(*(t[..., rows, :] for t in (m.n, m.d, m.r, m.s)))
        crop = torch.tensor([[top, 0, height, width]]).expand(b, 4)
        img = (colocated(piece, (0.0, 0.0, h), lamp_intensity, crop) * scale).clamp(0, 1)
        parts.append(F.avg_pool2d(img, factor))
    return torch.cat(parts, dim=2)


def prior_term(x: Tensor, x0: Tensor, weights: Mapping[str, float]) -> Tensor:
    """Sum over maps of weight x mean squared difference of network tensors ``(B, 10, H, W)``."""
    total = x.new_zeros(())
    for name, w in weights.items():
        if w:
            sl = NETWORK_SLICES[name]
            total = total + w * (x[:, sl] - x0[:, sl]).pow(2).mean()
    return total


def fitted(moved: Tensor | None) -> bool:
    """Whether ``moved`` holds position offsets being fitted (not known or nominal ones)."""
    return moved is not None and moved.requires_grad


def level_targets(full: Targets, m0: SVBRDF, size: int) -> Targets:
    """``full`` at ``size`` px, anchored to the start ``m0`` (:meth:`Targets.anchored`)."""
    return full if size == full.size else full.anchored(m0, size)


@torch.no_grad()
def measured_data(m: SVBRDF, targets: Targets, moved: Tensor | None = None) -> float:
    """The data term of ``m`` area-downsampled to the targets' size: one resolution at
    which to compare a start with its refinement, with bounded memory."""
    size = targets.size
    return float(data_term(m if m.resolution[0] == size else m.resize(size), targets, moved))


# ---- the plugin interface ------------------------------------------------------------
@dataclass
class Refinement:
    """Refined maps and what the refinement did (``report``: ``refiner``,
    ``data_before``, ``data_after``, ``data_px``, ``iterations``, ``time_s``, ...), and the
    ``(2, 3)`` position offsets the maps were fitted with (``None``: nominal)."""

    svbrdf: SVBRDF
    report: dict[str, Any]
    moved: Tensor | None = None


class Refiner(ABC):
    """Base of the ``refiner`` plugins.

    Args (the shared ones; subclasses add their own):
        time_s: stop after this many seconds (or after the iterations, whichever first).
        prior: weight of each map's squared network-space distance to the estimate.
        target: ``raw`` | ``denoised`` (:func:`capture_targets`).
        saturation: over-exposure threshold of the inputs.
        max_size: the largest resolution refined as a whole image; larger images are
            refined at this size or tile-wise (the data term is reported at
            ``REPORT_PX``).
        positions: ``fixed``: the flash/camera at the nominal capture positions; ``free``:
            each shot's position offset is fitted with the maps (hand-held shots miss the
            nominal point by about ``position_sigma``: CONVENTIONS section 5), under the prior
            ``position_prior`` x the sum of squared offsets in units of ``position_sigma``.
    """

    name = "?"
    # Tuned on the validation files (benchmarks/RESULTS.md, session 6); refiner=maps has its
    # own (session 18).
    default_prior: Mapping[str, float] = MappingProxyType(
        {"normal": 1.0, "diffuse": 10.0, "roughness": 10.0, "specular": 1.0})

    def __init__(self, time_s: float = 20.0, prior: Mapping[str, float] | None = None,
                 target: str = "raw", saturation: float = 0.95, max_size: int = 512,
                 positions: str = "free", position_sigma: Sequence[float] = (0.2, 0.2, 1.0),
                 position_prior: float = 0.0) -> None:
        prior = dict(self.default_prior if prior is None else prior)
        unknown = sorted(set(prior) - set(MAP_NAMES))
        if unknown:
            raise ConfigError(f"refiner.prior: unknown maps {unknown}; known: "
                              f"{', '.join(MAP_NAMES)}")
        if any(float(v) < 0 for v in prior.values()):
            raise ConfigError(f"refiner.prior weights must be >= 0, got {prior}")
        if not time_s > 0:
            raise ConfigError(f"refiner.time_s must be > 0, got {time_s}")
        check_choice("refiner.target", target, TARGETS)
        if not 0 < saturation <= 1:
            raise ConfigError(f"refiner.saturation must be in (0, 1], got {saturation}")
        if max_size < 8:
            raise ConfigError(f"refiner.max_size must be >= 8 px, got {max_size}")
        check_choice("refiner.positions", positions, POSITIONS)
        sigma = list(position_sigma)
        if len(sigma) != 3 or not all(float(v) > 0 for v in sigma):
            raise ConfigError(f"refiner.position_sigma must be three numbers > 0 (x, y, z), "
                              f"got {position_sigma!r}")
        if not float(position_prior) >= 0:
            raise ConfigError(f"refiner.position_prior must be >= 0, got {position_prior}")
        self.positions, self.position_prior = positions, float(position_prior)
        self.position_sigma = torch.tensor([float(v) for v in sigma])
        self.time_s, self.target, self.saturation = float(time_s), target, float(saturation)
        self.prior = {k: float(prior.get(k, 0.0)) for k in MAP_NAMES}
        self.max_size = int(max_size)

    def targets(self, model: MaterialModel, near: Tensor, far: Tensor, facts: CaptureFacts,
                est: Estimate) -> Targets:
        return capture_targets(near, far, est, facts,
                               model.exposure_ratio, self.target,
                               self.saturation)

    def offsets(self, facts: CaptureFacts) -> Tensor | None:
        """The ``(2, 3)`` near/far position offsets to fit, starting from ``facts.moved``
        (or 0), when ``positions: free``; else ``facts.moved`` as it is."""
        if self.positions == "fixed":
            return facts.moved
        start = torch.zeros(2, 3) if facts.moved is None else facts.moved.detach().clone()
        return start.requires_grad_(True)

    @staticmethod
    def position_groups(moved: Tensor | None) -> list[dict[str, Any]]:
        """The Adam parameter group of offsets being fitted (none for fixed positions)."""
        return [{"params": [moved], "lr": POSITION_LR}] if fitted(moved) else []

    def position_term(self, moved: Tensor | None) -> Tensor | float:
        """The fitted offsets' prior: ``position_prior`` x sum of ``(offset / sigma)^2``."""
        if not fitted(moved):
            return 0.0
        return self.position_prior * (moved / self.position_sigma).pow(2).sum()

    @staticmethod
    def finished(svbrdf: SVBRDF, report: dict[str, Any], moved: Tensor | None) -> Refinement:
        """The refinement, its report with the offsets the maps were fitted with."""
        if moved is None:
            return Refinement(svbrdf, report)
        moved = moved.detach()
        return Refinement(svbrdf, {**report, "positions_moved": [
            [round(float(v), 4) for v in row] for row in moved]}, moved)

    @staticmethod
    def report_size(height: int) -> int:
        """The resolution at which every refiner reports its data term."""
        return min(height, REPORT_PX)

    @abstractmethod
    def __call__(self, model: MaterialModel, near: Tensor, far: Tensor, facts: CaptureFacts,
                 est: Estimate) -> Refinement:
        """Refine ``est`` of registered, linear, clipped captures ``(1, 3, H, W)``."""


def positive_ints(name: str, values: Sequence[int] | int) -> list[int]:
    """A list of positive ints from a config value, or a one-line ConfigError."""
    items = [values] if isinstance(values, int) else list(values)
    if not items or any(not isinstance(v, int) or isinstance(v, bool) or v < 0 for v in items):
        raise ConfigError(f"refiner.{name} must be a non-empty list of integers >= 0, got "
                          f"{values!r}")
    return items


def non_negative_int(name: str, value: Any) -> int:
    """A count >= 0 from a config value (``refiner.NAME``), or a one-line ConfigError."""
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise ConfigError(f"refiner.{name} must be an integer >= 0, got {value!r}")
    return value


def positive_float(name: str, value: Any) -> float:
    """A number > 0 from a config value (``refiner.NAME``), or a one-line ConfigError."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise ConfigError(f"refiner.{name} must be > 0, got {value!r}")
    return float(value)


def build(node: Mapping[str, Any] | DictConfig | None) -> Refiner:
    """The refiner a config node (``cfg.refiner``) selects."""
    from omegaconf import DictConfig, OmegaConf

    plugins.discover()
    spec = OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node
    return registry.build("refiner", spec or {"name": "none"})


def refined_estimate(refiner: Refiner, model: MaterialModel, near: Tensor, far: Tensor,
                     facts: CaptureFacts, est: Estimate) -> tuple[Estimate, dict[str, Any]]:
    """``est`` with the refined maps, and the refinement's report (the tasks' hook)."""
    out = refiner(model, near, far, facts, est)
    return replace(est, svbrdf=out.svbrdf), out.report


def pyramid(size: int, levels: int) -> list[int]:
    """``levels`` sizes from coarse to ``size``, halving each level (at least 8 px)."""
    return [max(8, math.ceil(size / 2**k)) for k in reversed(range(levels))]


class Clock:
    """Elapsed time against a budget."""

    def __init__(self, budget_s: float) -> None:
        self.start, self.budget_s = time.perf_counter(), budget_s

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def over(self) -> bool:
        return self.elapsed >= self.budget_s
