"""``task=experiment`` (selected by ``+experiment=NAME``): train and evaluate variants.

An experiment file lists ``study.variants`` (name -> config overrides) and
``study.stages`` (what each variant trains, in order; the joint stage starts from the
variant's stage-1 bundles); with ``study.train_once`` the stages are trained once in
``OUT/shared/`` and the variants differ only in how they are evaluated. Each variant
runs in ``OUT/variants/<name>/`` and is marked done by ``done.json``: re-running with
the same ``hydra.run.dir`` skips finished variants (and finished training stages).
Variants share the test set, seeds and metrics. Results: ``results.csv``, ``results.md``
and ``results.png``.
"""

from __future__ import annotations

import csv
import json
import logging
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from nfp import registry
from nfp.app.loading import build_method, compose_config
from nfp.app.runner import save_resolved_config
from nfp.errors import ConfigError
from nfp.evaluation.plots import bar_chart
from nfp.evaluation.protocol import markdown_table
from nfp.evaluation.testset import evaluate, metric_keys
from nfp.io import atomic_write
from nfp.io.records import write_json
from nfp.registry import register

log = logging.getLogger("nfp.experiment")
DONE = "done.json"


def base_overrides(cfg: DictConfig) -> list[str]:
    """The overrides this run was started with (command line, or ``study.overrides``)."""
    if HydraConfig.initialized():
        given = list(HydraConfig.get().overrides.task)
    else:
        given = list(cfg.study.get("overrides") or [])
    return [o for o in given if not o.startswith(("hydra.", "task=", "study."))]


def train_stages(cfg: DictConfig, base: list[str], root: Path) -> Path:
    """Train ``study.stages`` in order under ``root`` (finished stages are kept); the joint
    stage starts from the stage-1 bundles. Returns the last bundle."""
    bundles: dict[str, Path] = {}
    last = None
    for stage in cfg.study.stages:
        init = [f"train.init.{c}={bundles[c]}" for c in ("denoiser", "predictor")
                if stage == "joint" and c in bundles]
        sdir = root / stage
        if not (sdir / "bundle" / "config.json").is_file():
            tcfg = compose_config([*base, "task=train", f"stage={stage}", *init])
            save_resolved_config(tcfg, sdir)
            registry.get("task", "train")(tcfg, sdir)
        bundles["denoiser" if stage == "denoiser" else "predictor"] = last = sdir / "bundle"
    if last is None:
        raise ConfigError("study.stages is empty and the variant names no baseline")
    return last


def run_variant(cfg: DictConfig, name: str, overrides: list[str], vdir: Path,
                shared: Path | None) -> dict[str, Any]:
    """Evaluate the variant's baseline, or its trained bundle (``shared``: trained once
    for all variants, which then differ only in evaluation)."""
    base = [*base_overrides(cfg), *overrides]
    ecfg = compose_config([*base, "task=eval"])
    if not ecfg.get("baseline"):
        ecfg.checkpoint = str(shared or train_stages(cfg, base, vdir))
    method, label = build_method(ecfg)
    record, _ = evaluate(method, f"{name} ({label})", ecfg)
    return record


@register("task", "experiment")
def experiment_task(cfg: DictConfig, out_dir: Path) -> dict[str, Any]:
    """Run every variant of ``cfg.study`` (skipping finished ones) and tabulate them."""
    study = cfg.study
    variants: dict[str, list[str]] = OmegaConf.to_container(study.variants, resolve=True)
    shared = None
    if study.get("train_once"):
        shared = train_stages(cfg, base_overrides(cfg), out_dir / "shared")
    results = {}
    for name, overrides in variants.items():
        vdir = out_dir / "variants" / name
        done = vdir / DONE
        if done.is_file():
            log.info("variant %s already finished: %s", name, done)
            results[name] = json.loads(done.read_text())
            continue
        log.info("variant %s: %s", name, " ".join(overrides) or "(defaults)")
        record = run_variant(cfg, name, list(overrides), vdir, shared)
        write_json(done, record)
        results[name] = record
    names = list(results)
    keys = metric_keys([results[n]["mean"] for n in names])
    with atomic_write(out_dir / "results.csv") as tmp, tmp.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["variant", "materials", *keys])
        for n in names:
            writer.writerow([n, results[n]["count"], *(results[n]["mean"].get(k) for k in keys)])
    table = markdown_table(["variant", "materials", *keys],
                           [[n, results[n]["count"], *(results[n]["mean"].get(k) for k in keys)]
                            for n in names])
    with atomic_write(out_dir / "results.md") as tmp:
        tmp.write_text(f"# {study.name}\n\n{table}")
    shown = [k for k in keys if any(results[n]["mean"].get(k) is not None for n in names)]
    bar_chart(names, {k: [results[n]["mean"].get(k) for n in names] for k in shown},
              out_dir / "results.png", str(study.name))
    print(table, end="")
    print(f"outputs: {out_dir}")
    return {"study": str(study.name), "results": {n: results[n]["mean"] for n in names}}


experiment_task.resumable = True  # type: ignore[attr-defined]  (re-runs skip finished variants)
