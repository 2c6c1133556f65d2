"""``task=eval``: metrics of a trained bundle or a baseline on a fixed test set."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from nfp import registry
from nfp.app.loading import load_checkpoint
from nfp.errors import ConfigError, NfpError
from nfp.evaluation.protocol import (
    Method,
    ModelMethod,
    RefinedMethod,
    Scene,
    as_material,
    first_view,
    grid_row,
    markdown_table,
    summarise,
)
from nfp.io import write_png
from nfp.io.outputs import StagedOutputs
from nfp.io.viz import contact_sheet
from nfp.learn import refinement
from nfp.learn.data import dataset
from nfp.physics.metrics import capture_rmse, render_configs
from nfp.registry import register

log = logging.getLogger("nfp.eval")
KEYS = ["N", "D", "R", "S", "render_rmse", "lpips"]
DENOISE_KEY = "denoise_rmse"  # only for methods with a denoiser, hand-held inputs
NOISY_KEY = "noisy_rmse"  # the noisy inputs' RMSE to the ideal captures, beside it


def metric_keys(rows: list[dict[str, Any]]) -> list[str]:
    """The metric columns of per-material rows or mean records: the denoiser's two only
    where one of them has them."""
    return KEYS + ([DENOISE_KEY, NOISY_KEY] if any(DENOISE_KEY in r for r in rows) else [])


def warn_capture_mismatch(cfg: DictConfig, trained: dict[str, float], name: str) -> bool:
    """Warn when the test captures are rendered at other distances than ``name`` was
    trained for (the model is told its own, so its relation geometry would be wrong)."""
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


def build_method(cfg: DictConfig) -> tuple[Method, str]:
    """The method ``cfg`` names: ``baseline=NAME`` or ``checkpoint=BUNDLE``, whose
    estimates ``refiner=NAME`` refines (labelled ``BUNDLE + refiner=NAME``)."""
    refiner = refinement.build(cfg.get("refiner"))
    if cfg.get("baseline"):
        if refiner.name != "none":
            raise ConfigError(f"refiner={refiner.name} refines a checkpoint's estimate; "
                              f"baseline={cfg.baseline.name} has none (use refiner=none)")
        return registry.build("baseline", cfg.baseline), f"baseline={cfg.baseline.name}"
    if cfg.get("checkpoint"):
        model = load_checkpoint(cfg)
        warn_capture_mismatch(cfg, model.capture, str(cfg.checkpoint))
        if refiner.name == "none":
            return ModelMethod(model), str(cfg.checkpoint)
        return (RefinedMethod(model, refiner, refinement.CaptureFacts.from_config(cfg),
                              int(cfg.infer.tile), int(cfg.infer.overlap)),
                f"{cfg.checkpoint} + refiner={refiner.name}")
    raise ConfigError("task=eval needs checkpoint=BUNDLE or baseline=NAME "
                      f"(baselines: {', '.join(registry.registry('baseline').names())})")


def evaluate(method: Method, label: str, cfg: DictConfig) -> tuple[dict[str, Any], list]:
    """Run ``method`` on the test set; returns the metrics record and the grid rows."""
    ev = cfg.eval
    if ev.inputs not in ("ideal", "handheld"):
        raise ConfigError(f"eval.inputs must be ideal or handheld, got '{ev.inputs}'")
    ds = dataset(cfg, "test", int(ev.resolution))
    metrics = [registry.build("metric", node)
               for node in OmegaConf.to_container(cfg.metrics, resolve=True).values()]
    render_seed = int(cfg.metrics.get("render_rmse", {}).get("seed", 0))
    rows, failures, grid = [], [], []
    for i in tqdm(range(len(ds)), desc=f"eval {label}", unit="material"):
        sample = ds[i]
        gt = as_material(sample["maps"])
        near, far = ((sample["near"], sample["far"]) if ev.inputs == "ideal"
                     else (sample["noisy_near"], sample["noisy_far"]))
        scene = Scene(i, near[None], far[None], cfg.capture.near, cfg.capture.far,
                      cfg.capture.lamp_intensity, _material=gt)
        try:
            est = method(scene).validate(f"{label}: estimate of {ds.describe(i)}")
        except NfpError as exc:  # one failing material does not lose the others
            failures.append({"index": i, "material": ds.describe(i), "error": str(exc)})
            log.error("material %d (%s) failed: %s", i, ds.describe(i), exc)
            continue
        row: dict[str, Any] = {"index": i, "material": ds.describe(i)}
        for metric in metrics:
            row.update(metric(est, gt, i))
        if isinstance(method, RefinedMethod):
            row["refine"] = method.last_report
        # RMSE of the denoised captures to the ideal ones, next to the noisy inputs' own
        # (the denoiser helps where it is lower; ideal inputs would give 0 for both)
        if hasattr(method, "denoise") and ev.inputs == "handheld":
            clean = sample["near"][None], sample["far"][None]
            row[DENOISE_KEY] = float(capture_rmse(*method.denoise(scene.near, scene.far), *clean))
            row[NOISY_KEY] = float(capture_rmse(scene.near, scene.far, *clean))
        rows.append(row)
        if len(grid) < int(ev.grid_rows):
            configs = render_configs(1, render_seed, i)
            grid.append(grid_row(scene.near, scene.far, gt, est,
                                 (first_view(gt, configs), first_view(est, configs)),
                                 cfg.capture.gamma))
    keys = metric_keys(rows)
    record = {"method": label, "count": len(rows), "mean": summarise(rows, keys),
              "per_material": rows, "failures": failures}
    return record, grid


@register("task", "eval")
def eval_task(cfg: DictConfig, out_dir: Path) -> dict[str, Any]:
    """Write ``metrics.json``, ``table.md`` and ``grid.png``."""
    method, label = build_method(cfg)
    record, grid = evaluate(method, label, cfg)
    keys = list(record["mean"])
    table = markdown_table(["method", "materials", *keys],
                           [[label, record["count"], *(record["mean"][k] for k in keys)]])
    with StagedOutputs(out_dir) as out:
        out.path("metrics.json").write_text(json.dumps(record, indent=2))
        out.path("table.md").write_text(table)
        if grid:
            write_png(out.path("grid.png"), contact_sheet(grid, tile=128), bits=8)
    print(table, end="")
    if record["failures"]:
        print(f"{len(record['failures'])} materials failed; see metrics.json")
    print(f"outputs: {out_dir}")
    return record
