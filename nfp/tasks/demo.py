"""``task=demo`` (the default): until a trained model ships, the render task on a
procedural material, so a fresh install shows the forward model working offline."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from nfp.registry import register
from nfp.tasks.render import render_task


@register("task", "demo")
def demo_task(cfg: DictConfig, out_dir: Path) -> dict[str, Any]:
    summary = render_task(cfg, out_dir)
    print(f"nfp demo: rendered a near/far capture of {summary['material']}")
    print(f"  K_L = {summary['k_l']:.3f}, over-exposed: {100 * summary['saturated_fraction']:.1f}%")
    print(f"  outputs: {out_dir} (open preview.png)")
    return summary
