"""``task=eval``: metrics of a trained bundle or a baseline on a fixed test set."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from nfp.app.loading import build_method
from nfp.evaluation.protocol import markdown_table
from nfp.evaluation.testset import evaluate
from nfp.io import write_png
from nfp.io.outputs import StagedOutputs
from nfp.io.records import json_text
from nfp.io.viz import contact_sheet
from nfp.registry import register


def per_material_table(record: dict[str, Any]) -> str:
    """Each material's figures, the worst of each column in bold: a mean can hang on one
    material (the held-out files' D does), and this says which."""
    keys = [k for k, v in record["mean"].items() if v is not None]
    rows = record["per_material"]
    worst = {k: max((r[k] for r in rows if r.get(k) is not None), default=None) for k in keys}

    def cell(r: dict[str, Any], k: str) -> Any:
        v = r.get(k)
        return f"**{v:.4f}**" if v is not None and v == worst[k] and len(rows) > 1 else v

    return markdown_table(["index", "material", *keys],
                          [[r["index"], r["material"], *(cell(r, k) for k in keys)] for r in rows])


@register("task", "eval")
def eval_task(cfg: DictConfig, out_dir: Path) -> dict[str, Any]:
    """Write ``metrics.json``, ``table.md`` (the means, then each material) and
    ``grid.png``."""
    method, label = build_method(cfg)
    record, grid = evaluate(method, label, cfg)
    keys = list(record["mean"])
    table = markdown_table(["method", "materials", *keys],
                           [[label, record["count"], *(record["mean"][k] for k in keys)]])
    with StagedOutputs(out_dir) as out:
        out.path("metrics.json").write_text(json_text(record))
        out.path("table.md").write_text(f"{table}\n### Per material\n\n"
                                        f"{per_material_table(record)}")
        if grid:
            write_png(out.path("grid.png"), contact_sheet(grid, tile=128), bits=8)
    print(table, end="")
    if record["failures"]:
        print(f"{len(record['failures'])} materials failed; see metrics.json")
    print(f"outputs: {out_dir}")
    return record
