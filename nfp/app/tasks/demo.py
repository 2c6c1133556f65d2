"""``task=demo`` (the default of ``python -m nfp``): the whole method on a known material.

A procedural material (or ``input.maps``) is rendered into a near/far capture with
hand-held noise (position offsets and low-SNR noise, 8-bit), then the default model
(or ``checkpoint=BUNDLE``) denoises, builds the relation map and predicts the maps.
OUT gets the estimated maps, ``preview.png`` (ground truth against estimate),
``metrics.json`` (the evaluation protocol on this material), ``viewer.html`` and
``material.gltf``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from nfp import registry
from nfp.app.loading import load_checkpoint
from nfp.io import save_maps_folder, write_png
from nfp.io.export import run_exporters
from nfp.io.maps import material_from_config
from nfp.io.outputs import StagedOutputs
from nfp.io.records import write_json
from nfp.io.viz import contact_sheet, robust_normalize
from nfp.learn import refinement
from nfp.learn.data import quantize
from nfp.learn.inference import estimate
from nfp.physics.metrics import render_configs, rerender
from nfp.physics.render import to_ldr
from nfp.registry import register

HEADLINE = ("N", "D", "R", "S", "render_rmse")


@register("task", "demo")
def demo_task(cfg: DictConfig, out_dir: Path) -> dict[str, Any]:
    start = time.perf_counter()
    truth, what = material_from_config(cfg)
    cap = cfg.capture
    gen = torch.Generator().manual_seed(int(cfg.seed))
    shots = registry.build("noise", cfg.noise)(truth, cap.near, cap.far, cap.lamp_intensity, gen)
    near, far = (quantize(t, cap.gamma, 8) for t in (shots.near, shots.far))
    model = load_checkpoint(cfg)
    est = estimate(model, near, far, cap.near, cap.far, cap.exposure_ratio,
                   int(cfg.infer.tile), int(cfg.infer.overlap), int(cfg.infer.symmetries),
                   str(cfg.infer.fill))
    est, refined = refinement.refined_estimate(refinement.build(cfg.refiner), model, near, far,
                                               refinement.CaptureFacts.from_config(cfg), est)
    maps = est.svbrdf.to("cpu")
    has_denoiser = model.config["denoiser"]["name"] != "none"
    metrics: dict[str, Any] = {}
    for node in OmegaConf.to_container(cfg.metrics, resolve=True).values():
        metrics.update(registry.build("metric", node)(maps, truth, 0))
    views = render_configs(3, 0, 0)
    relit = [rerender(m, views) for m in (truth, maps)]
    sheet = contact_sheet([
        [("near (hand-held)", to_ldr(near, cap.gamma)), ("far (hand-held)", to_ldr(far, cap.gamma)),
         *([("denoised near", to_ldr(est.near, cap.gamma)),
            ("denoised far", to_ldr(est.far, cap.gamma))] if has_denoiser else
           [("relation (log)", robust_normalize(est.relation.relation_log)),
            ("over-exposed", est.relation.mask)])],
        *[[(f"{label} normal", (m.n + 1) / 2), (f"{label} diffuse", m.d),
           (f"{label} roughness", m.r), (f"{label} specular", m.s)]
          for label, m in (("true", truth), ("estimated", maps))],
        [(f"{label} relit {i + 1}", relit[k][i]) for i in range(2)
         for k, label in enumerate(("true", "est."))],
    ])
    with StagedOutputs(out_dir) as out:
        save_maps_folder(maps, out.path("maps"))
        save_maps_folder(truth, out.path("ground_truth"))
        write_png(out.path("preview.png"), sheet, bits=8)
        run_exporters(cfg, maps, out.staging, f"nfp demo: {what}")
        record = {"material": what, "checkpoint": str(cfg.checkpoint or "default model"),
                  "metrics": metrics, "refine": refined,
                  "wall_time_s": round(time.perf_counter() - start, 2)}
        write_json(out.path("metrics.json"), record)
    shown = " ".join(f"{k}={metrics[k]:.4f}" for k in HEADLINE if metrics.get(k) is not None)
    print(f"nfp demo: estimated the maps of {what} from a simulated hand-held near/far capture "
          f"in {record['wall_time_s']:.1f} s")
    print(f"  RMSE against the true maps: {shown}")
    print(f"  outputs: {out_dir} (open preview.png, or viewer.html to relight the estimate)")
    return record
