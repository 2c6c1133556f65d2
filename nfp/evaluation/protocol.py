"""Evaluating an estimation method on a fixed set of materials.

A *method* is anything callable as ``method(scene) -> SVBRDF``: a trained model
(:class:`ModelMethod`) or a ``baseline`` plugin. A :class:`Scene` carries the inputs every
method gets (the near/far pair) and, for synthetic scenes, a renderer of further shots
for multi-image baselines (it never hands out the ground truth).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import torch
from omegaconf import DictConfig
from torch import Tensor

from nfp.io.viz import Tile
from nfp.learn.detail import DEFAULT_DETAIL
from nfp.learn.fill import DEFAULT_FILL
from nfp.learn.inference import DEFAULT_SYMMETRIES, OVERLAP, TILE, estimate
from nfp.learn.model import MaterialModel
from nfp.learn.refinement import CaptureFacts, Refiner
from nfp.physics.metrics import RenderConfigs, rerender
from nfp.physics.render import colocated, to_ldr
from nfp.physics.svbrdf import SVBRDF

log = logging.getLogger("nfp.eval")


@dataclass
class Scene:
    """One evaluation scene.

    Attributes:
        index: material index (seeds the re-rendering configurations).
        near, far: clipped linear captures ``(1, 3, H, W)``.
        h_near, h_far, lamp_intensity: the capture setup.
        positions: where the near and the far shot were taken from, ``(2, 3)`` (synthetic
            scenes: the hand-held offsets included; ``None``: unknown, a real capture).
    """

    index: int
    near: Tensor
    far: Tensor
    h_near: float
    h_far: float
    lamp_intensity: float
    _material: SVBRDF | None = field(default=None, repr=False)
    positions: Tensor | None = None

    def shots(self, positions: Tensor) -> Tensor:
        """Extra co-located captures from ``positions`` ``(n, 3)``, clipped linear
        ``(n, 3, H, W)``; only synthetic scenes can render them."""
        if self._material is None:
            raise RuntimeError("this scene has no renderable material (real capture)")
        m = self._material
        many = SVBRDF(*(t.expand(len(positions), -1, -1, -1) for t in (m.n, m.d, m.r, m.s)))
        return colocated(many, positions.to(m.n), self.lamp_intensity).clamp(0, 1)


Method = Callable[[Scene], SVBRDF]


class ModelMethod:
    """A trained :class:`MaterialModel` as an evaluation method: :func:`estimate` of the
    scene's captures at the scene's distances (``task=eval`` warns where they are not those
    the model was trained for) and the model's exposure ratio, averaged over
    ``symmetries`` symmetries of the square, with ``fill`` (:mod:`nfp.learn.fill`) and,
    for scenes larger than the model's training resolution, ``detail``
    (:mod:`nfp.learn.detail`)."""

    def __init__(self, model: MaterialModel, symmetries: int = DEFAULT_SYMMETRIES,
                 fill: str = DEFAULT_FILL, detail: str = DEFAULT_DETAIL) -> None:
        self.model, self.symmetries, self.fill = model.eval(), symmetries, fill
        self.detail = detail

    def distances(self, scene: Scene) -> tuple[float, float]:
        """The near and far distances the model is told."""
        return scene.h_near, scene.h_far

    def __call__(self, scene: Scene) -> SVBRDF:
        ratio = self.model.exposure_ratio
        est = estimate(self.model, scene.near, scene.far, *self.distances(scene), ratio,
                       symmetries=self.symmetries, fill=self.fill, detail=self.detail)
        return est.svbrdf.to("cpu")

    @torch.no_grad()
    def denoise(self, near: Tensor, far: Tensor) -> tuple[Tensor, Tensor]:
        """The model's denoised captures ``(1, 3, H, W)`` each."""
        dev = next(self.model.parameters()).device
        out = self.model.denoiser(near.to(dev), far.to(dev))
        return out[0].cpu(), out[1].cpu()


class RefinedMethod(ModelMethod):
    """A model whose estimate ``refiner`` fits to the scene's captures; ``last_report`` is
    the last refinement's report.

    Args:
        facts: the capture facts of the test set (distances and lamp come from each scene).
        tile, overlap, symmetries, fill, detail: tiling, symmetry ensemble, fill and
            detail of the estimate.
    """

    def __init__(self, model: MaterialModel, refiner: Refiner, facts: CaptureFacts,
                 tile: int = TILE, overlap: int = OVERLAP,
                 symmetries: int = DEFAULT_SYMMETRIES, fill: str = DEFAULT_FILL,
                 detail: str = DEFAULT_DETAIL) -> None:
        super().__init__(model, symmetries, fill, detail)
        self.refiner, self.facts, self.tile, self.overlap = refiner, facts, tile, overlap
        self.last_report: dict[str, Any] = {}

    def __call__(self, scene: Scene) -> SVBRDF:
        dev = next(self.model.parameters()).device
        near, far = scene.near.to(dev), scene.far.to(dev)
        facts = replace(self.facts, h_near=scene.h_near, h_far=scene.h_far,
                        lamp_intensity=scene.lamp_intensity)
        est = estimate(self.model, near, far, facts.h_near, facts.h_far, facts.exposure_ratio,
                       self.tile, self.overlap, self.symmetries, self.fill, self.detail)
        out = self.refiner(self.model, near, far, facts, est)
        self.last_report = out.report
        return out.svbrdf.to("cpu")


def summarise(rows: list[dict[str, Any]], keys: list[str]) -> dict[str, float | None]:
    """Mean of each key over the materials that have a value for it (``None`` if none)."""
    out: dict[str, float | None] = {}
    for k in keys:
        vals = [r[k] for r in rows if r.get(k) is not None]
        out[k] = float(sum(vals) / len(vals)) if vals else None
    return out


def markdown_table(header: list[str], rows: list[list[Any]]) -> str:
    """A GitHub-flavoured Markdown table; floats with 4 decimals, ``None`` as ``n/a``."""

    def fmt(v: Any) -> str:
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return "n/a"
        return f"{v:.4f}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def grid_row(near: Tensor, far: Tensor, gt: SVBRDF, est: SVBRDF, render_pair: tuple[Tensor, Tensor],
             gamma: float) -> list[Tile]:
    """Inputs | GT maps | estimated maps | a re-rendering pair (the paper's Fig. 10)."""
    row: list[Tile] = [("near", to_ldr(near, gamma)), ("far", to_ldr(far, gamma))]
    for label, m in (("GT", gt), ("est.", est)):
        row += [(f"{label} normal", (m.n + 1) / 2), (f"{label} diffuse", m.d),
                (f"{label} rough.", m.r), (f"{label} spec.", m.s)]
    row += [("render GT", render_pair[0]), ("render est.", render_pair[1])]
    return row


def as_material(maps: Tensor) -> SVBRDF:
    """A network-space sample ``(10, H, W)`` as a one-material SVBRDF."""
    return SVBRDF.from_network(maps.unsqueeze(0))


@torch.no_grad()
def first_view(m: SVBRDF, configs: RenderConfigs) -> Tensor:
    """The first re-rendering configuration's image ``(3, H, W)`` (for grids)."""
    return rerender(m, RenderConfigs(configs.lights[:1], configs.cameras[:1]))[0]


def warn_capture_mismatch(cfg: DictConfig, trained: dict[str, float], name: str) -> bool:
    """Warn when the test captures are rendered at other distances than ``name`` was
    trained for (the model is told them, but it has not learnt their near-field geometry)."""
    keys = ("near", "far", "exposure_ratio")
    test = {k: float(cfg.capture[k]) for k in keys}
    model = {k: float(trained.get(k, 1.0 if k == "exposure_ratio" else test[k])) for k in keys}
    if all(abs(test[k] - model[k]) <= 1e-6 * max(1.0, abs(model[k])) for k in keys):
        return False
    log.warning("the test captures (capture.near=%g, far=%g, exposure_ratio=%g) differ from "
                "those %s was trained for (%g, %g, %g): expect worse maps", test["near"],
                test["far"], test["exposure_ratio"], name, model["near"], model["far"],
                model["exposure_ratio"])
    return True
