"""``task=register``: map the far photo onto the near photo's frame and show the result."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from nfp import registry
from nfp.capture.heights import measure_heights
from nfp.capture.pairs import material_square, overlay, size_checks
from nfp.capture.quality import quality_config
from nfp.capture.registration import RegistrationError, warp_to_near
from nfp.errors import ConfigError, InputError
from nfp.io import write_png
from nfp.io.outputs import StagedOutputs
from nfp.io.photos import load_photo
from nfp.io.records import write_json
from nfp.registry import register


@register("task", "register")
def register_task(cfg: DictConfig, out_dir: Path) -> dict[str, Any]:
    """Write ``far_registered.png``, ``homography.json`` and ``overlay.png``."""
    if not (cfg.input.near and cfg.input.far):
        raise ConfigError("task=register needs input.near=FILE and input.far=FILE")
    gamma = float(cfg.capture.gamma)
    near = load_photo(cfg.input.near, gamma)
    far = load_photo(cfg.input.far, gamma)
    size_checks(near, far, quality_config(cfg))
    registrar = registry.build("registration", cfg.registration)
    try:
        reg = registrar(near.linear, far.linear)
    except RegistrationError as e:
        raise InputError(far.path, f"cannot be registered onto {near.path.name}: {e}") from None
    warped, valid = warp_to_near(far.linear, reg.H, near.linear.shape[:2])
    # the shots' heights task=infer would measure (infer.heights=auto), to check a capture
    heights, why = measure_heights(near, far, reg.H, material_square(valid))
    result = {**reg.to_json(), "near": str(near.path), "far": str(far.path),
              "coverage": float(valid.mean()),
              "heights": None if heights is None else heights.to_json(), "heights_note": why}
    with StagedOutputs(out_dir) as out:
        write_png(out.path("far_registered.png"), warped.clip(0, 1) ** (1 / gamma), bits=16)
        write_png(out.path("overlay.png"), overlay(near.linear, warped, gamma), bits=8)
        write_json(out.path("homography.json"), result)
    print(f"nfp register: {reg.method}, {reg.inliers} inliers, reprojection RMSE "
          f"{reg.rmse_px:.2f} px, the far photo covers {result['coverage']:.0%} of the near one")
    print(f"  shot heights: near {heights.near:.2f}, far {heights.far:.2f} half sides of the "
          "sample" if heights is not None else f"  shot heights not measured: {why}")
    print(f"  outputs: {out_dir} (check overlay.png: edges must line up across the squares)")
    return result
