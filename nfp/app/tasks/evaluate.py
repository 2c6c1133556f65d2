"""``task=eval``: metrics of a trained bundle or a baseline on a fixed test set."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from nfp.app.loading import build_method
from nfp.evaluation.protocol import markdown_table
from nfp.evaluation.testset import evaluate
from nfp.io import write_png
from nfp.io.outputs import StagedOutputs
from nfp.io.viz import contact_sheet
from nfp.registry import register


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
