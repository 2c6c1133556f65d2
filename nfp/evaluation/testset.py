"""The test protocol run: a method on a config's test set (CONVENTIONS section 6).

Kept apart from :mod:`nfp.evaluation.protocol` because the test set comes from
:mod:`nfp.learn.data`, which imports Lightning: the baselines and the CLI's start-up
import the protocol, not this.
"""

from __future__ import annotations

import logging
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from nfp import registry
from nfp.errors import NfpError, check_choice
from nfp.evaluation.protocol import (
    Method,
    RefinedMethod,
    Scene,
    as_material,
    first_view,
    grid_row,
    summarise,
)
from nfp.learn.data import dataset
from nfp.physics.metrics import capture_rmse, render_configs

log = logging.getLogger("nfp.eval")

KEYS = ["N", "D", "R", "S", "render_rmse", "lpips"]
DENOISE_KEY = "denoise_rmse"  # only for models: their denoised captures' RMSE to the ideal
NOISY_KEY = "noisy_rmse"  # the inputs' RMSE to the ideal captures, beside it (0 if ideal)


def metric_keys(rows: list[dict[str, Any]]) -> list[str]:
    """The metric columns of per-material rows or mean records: the denoiser's two only
    where one of them has them."""
    return KEYS + ([DENOISE_KEY, NOISY_KEY] if any(DENOISE_KEY in r for r in rows) else [])


def evaluate(method: Method, label: str, cfg: DictConfig, split: str = "test"
             ) -> tuple[dict[str, Any], list]:
    """Run ``method`` on the test set (or ``split="val"``: the validation set, to choose
    a checkpoint on); returns the metrics record and the grid rows."""
    ev = cfg.eval
    check_choice("eval.inputs", ev.inputs, ("ideal", "handheld"))
    ds = dataset(cfg, split, int(ev.resolution))
    metrics = [registry.build("metric", node)
               for node in OmegaConf.to_container(cfg.metrics, resolve=True).values()]
    render_seed = int(cfg.metrics.get("render_rmse", {}).get("seed", 0))
    rows, failures, grid = [], [], []
    for i in tqdm(range(len(ds)), desc=f"eval {label}", unit="material"):
        sample = ds[i]
        gt = as_material(sample["maps"])
        if ev.inputs == "ideal":
            near, far = sample["near"], sample["far"]
            positions = torch.tensor([[0.0, 0.0, cfg.capture.near],
                                      [0.0, 0.0, cfg.capture.far]])
        else:
            near, far = sample["noisy_near"], sample["noisy_far"]
            positions = sample["noisy_positions"]
        scene = Scene(i, near[None], far[None], cfg.capture.near, cfg.capture.far,
                      cfg.capture.lamp_intensity, _material=gt, positions=positions)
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
        # RMSE of the denoised captures to the ideal ones, next to the inputs' own: the
        # denoiser helps where it is lower, and on ideal inputs it should stay near 0
        if hasattr(method, "denoise"):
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
