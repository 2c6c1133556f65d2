"""``task=aggregate input.sweep=DIR``: one table and the relative-RMSE plot of a sweep.

Every run folder below DIR holding ``results.csv`` (an experiment) or ``metrics.json``
(an evaluation) is a point of the sweep; the swept keys are the config values that differ
between the runs' ``config_resolved.yaml``. RMSEs are also given relative to the run
whose swept value is closest to the paper's default (``capture.far`` 10,
``capture.near`` 2.414), as in the paper's Fig. 9.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from nfp.errors import ConfigError, InputError
from nfp.evaluation.plots import line_plot
from nfp.evaluation.protocol import markdown_table
from nfp.io.outputs import StagedOutputs
from nfp.registry import register

METRICS = ["N", "D", "R", "S", "render_rmse"]
REFERENCE = {"capture.far": 10.0, "capture.near": 2.414}
IGNORED = ("hydra", "checkpoint", "study.overrides")


def _flat(node: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(node, dict):
        out: dict[str, Any] = {}
        for k, v in node.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: json.dumps(node) if isinstance(node, list) else node}


def read_point(run: Path) -> tuple[dict[str, Any], dict[str, float | None]]:
    """A run's flattened config and its mean metrics (first variant of an experiment)."""
    cfg_file = run / "config_resolved.yaml"
    if not cfg_file.is_file():
        raise InputError(run, "has results but no config_resolved.yaml")
    flat = _flat(OmegaConf.to_container(OmegaConf.load(cfg_file), resolve=False))
    if (run / "results.csv").is_file():
        with (run / "results.csv").open() as f:
            first = next(csv.DictReader(f))
        metrics = {k: float(first[k]) if first.get(k) not in (None, "") else None
                   for k in METRICS}
    else:
        mean = json.loads((run / "metrics.json").read_text())["mean"]
        metrics = {k: mean.get(k) for k in METRICS}
    return flat, metrics


@register("task", "aggregate")
def aggregate_task(cfg: DictConfig, out_dir: Path) -> dict[str, Any]:
    if not cfg.input.get("sweep"):
        raise ConfigError("task=aggregate needs input.sweep=DIR (a multirun folder)")
    sweep = Path(cfg.input.sweep).expanduser()
    if not sweep.is_dir():
        raise InputError(sweep, "sweep folder not found")
    runs = sorted({p.parent for pat in ("*/results.csv", "*/metrics.json")
                   for p in sweep.glob(pat)}, key=lambda p: p.name)
    if len(runs) < 2:
        raise InputError(sweep, f"holds {len(runs)} finished runs; a sweep needs at least 2")
    points = [(run, *read_point(run)) for run in runs]
    keys = sorted({k for _, flat, _ in points for k in flat})
    swept = [k for k in keys if not k.startswith(IGNORED)
             and len({str(flat.get(k)) for _, flat, _ in points}) > 1]
    if not swept:
        raise InputError(sweep, "its runs do not differ in any config value")
    def order(value: Any) -> tuple[int, float | str]:
        return (0, float(value)) if isinstance(value, int | float) else (1, str(value))

    points.sort(key=lambda p: tuple(order(p[1].get(k)) for k in swept))
    x_key = swept[0]
    ref_value = REFERENCE.get(x_key)
    values = [p[1].get(x_key) for p in points]
    ref = (min(range(len(points)), key=lambda i: abs(float(values[i]) - ref_value))
           if ref_value is not None else 0)
    rows, relative = [], {k: [] for k in METRICS}
    for run, flat, metrics in points:
        rel = {k: (metrics[k] / points[ref][2][k] if metrics[k] is not None
                   and points[ref][2][k] else None) for k in METRICS}
        for k in METRICS:
            relative[k].append(rel[k])
        rows.append([run.name, *(flat.get(k) for k in swept), *(metrics[k] for k in METRICS),
                     *(rel[k] for k in METRICS)])
    header = ["run", *swept, *METRICS, *(f"{k}_rel" for k in METRICS)]
    table = markdown_table(header, rows)
    with StagedOutputs(out_dir) as out, out.path("aggregate.csv").open("w", newline="") as f:
        csv.writer(f).writerows([header, *rows])
        out.path("aggregate.md").write_text(f"# sweep {sweep}\n\n{table}")
        numeric = all(isinstance(v, int | float) for v in values)
        line_plot([float(v) for v in values] if numeric else list(range(len(values))),
                  relative, out.path("relative_rmse.png"), x_key,
                  f"RMSE relative to {x_key}={values[ref]}", f"sweep over {x_key}")
    print(table, end="")
    print(f"outputs: {out_dir}")
    return {"swept": swept, "runs": [r[0] for r in rows]}
