"""``task=render``: maps -> ideal near/far captures, relation map, mask and a preview."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig

from nfp import registry
from nfp.io import save_maps_folder, write_exr, write_png
from nfp.io.maps import material_from_config
from nfp.io.outputs import StagedOutputs, refuse_existing
from nfp.io.viz import contact_sheet, robust_normalize
from nfp.learn.model import resolve_device
from nfp.physics.relation import RelationResult
from nfp.physics.render import capture_pair, to_ldr
from nfp.physics.svbrdf import SVBRDF
from nfp.registry import register

log = logging.getLogger("nfp.physics.render")


@dataclass
class Rendered:
    """Ideal captures of a material and their relation map."""

    near: torch.Tensor  # (B, 3, H, W) linear, unclipped
    far: torch.Tensor
    relation: RelationResult


def render_pair(svbrdf: SVBRDF, cfg: DictConfig) -> Rendered:
    cap = cfg.capture
    near, far = capture_pair(svbrdf, cap.near, cap.far, cap.lamp_intensity)
    extractor = registry.build("relation", cfg.relation)
    rel = extractor(near.clamp(0, 1), far.clamp(0, 1), cap.near, cap.far, cap.exposure_ratio)
    return Rendered(near, far, rel)


def preview(svbrdf: SVBRDF, r: Rendered, gamma: float) -> list[list]:
    """Rows of labelled tiles: captures and relation; the four maps."""
    rel = r.relation
    return [
        [
            ("near (LDR)", to_ldr(r.near, gamma)),
            ("far (LDR)", to_ldr(r.far, gamma)),
            ("relation (log, stretched)", robust_normalize(rel.relation_log)),
            ("over-exposure mask", rel.mask),
        ],
        [
            ("normal", (svbrdf.n + 1) / 2),
            ("diffuse", svbrdf.d),
            ("roughness", svbrdf.r),
            ("specular", svbrdf.s),
        ],
    ]


# Written by every render (maps/ holds the maps as used).
RENDER_FILES = ("near.exr", "far.exr", "near.png", "far.png", "relation.exr", "mask.png",
                "preview.png", "maps")


@register("task", "render")
def render_task(cfg: DictConfig, out_dir: Path) -> dict[str, Any]:
    """Write near/far EXR and PNG captures, relation.exr, mask.png, maps/ and preview.png."""
    device = resolve_device(cfg.device)
    svbrdf, what = material_from_config(cfg)
    svbrdf = svbrdf.to(device)
    with torch.no_grad():
        r = render_pair(svbrdf, cfg)
    gamma = cfg.capture.gamma
    with StagedOutputs(out_dir) as out:
        write_exr(out.path("near.exr"), r.near[0])
        write_exr(out.path("far.exr"), r.far[0])
        write_png(out.path("near.png"), to_ldr(r.near[0], gamma), bits=16)
        write_png(out.path("far.png"), to_ldr(r.far[0], gamma), bits=16)
        write_exr(out.path("relation.exr"), r.relation.relation[0])
        write_png(out.path("mask.png"), r.relation.mask[0], bits=8)
        save_maps_folder(svbrdf.to("cpu"), out.path("maps"))
        write_png(out.path("preview.png"), contact_sheet(preview(svbrdf, r, gamma)), bits=8)
    summary = {
        "material": what,
        "k_l": float(r.relation.k_l[0]),
        "saturated_fraction": float(r.relation.mask.mean()),
        "out_dir": str(out_dir),
    }
    log.info("rendered %s: K_L = %.3f, %.1f%% over-exposed; outputs in %s", what,
             summary["k_l"], 100 * summary["saturated_fraction"], out_dir)
    return summary


def render_preflight(cfg: DictConfig, out_dir: Path) -> None:
    """A re-run into a rendered folder is refused before config_resolved.yaml is rewritten."""
    refuse_existing(out_dir, RENDER_FILES)


render_task.preflight = render_preflight  # type: ignore[attr-defined]  (nfp.app.runner.run calls it)
