"""``task=plugins``: every registered plugin with its kind and where it came from."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from nfp.io.records import write_json
from nfp.registry import all_entries, register


@register("task", "plugins")
def plugins_task(cfg: DictConfig, out_dir: Path) -> list[dict[str, str]]:
    """Print a kind / name / source table and write it to ``plugins.json``."""
    rows = [{"kind": e.kind, "name": e.name, "source": e.source} for e in all_entries()]
    widths = [max(len(r[k]) for r in [*rows, {"kind": "kind", "name": "name", "source": ""}])
              for k in ("kind", "name")]
    print(f"{'kind':<{widths[0]}}  {'name':<{widths[1]}}  source")
    for r in rows:
        print(f"{r['kind']:<{widths[0]}}  {r['name']:<{widths[1]}}  {r['source']}")
    write_json(out_dir / "plugins.json", rows)
    return rows
