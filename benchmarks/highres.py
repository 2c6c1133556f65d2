"""Maps above the training resolution: ``infer.detail``'s modes against the truth there.

For each of the first ``--count`` materials of a procedural set, generated and captured at
``--size`` px (the sample spans the same [-1, 1] square at any size, so a 1024-px material
is the 256-px one with finer detail; CONVENTIONS sections 1 and 5), every mode of
``--details`` estimates the maps at that size (:func:`nfp.learn.inference.estimate` with
its default symmetries and fill). Each is scored against the true maps at that size:
map RMSE (CONVENTIONS section 6) and the re-rendering RMSE over the first ``--views`` of
the protocol's seeded views of the material (30 in ``task=eval``; each view of a
1024-px material takes about 0.8 s to render on one core). Prints a table per input kind
with each mode's ratio to ``upsample`` and its estimate time; ``--json`` keeps every
material; ``--grid PNG`` draws the first material's maps, true and by each mode (the whole
maps, where levels that drift from tile to tile show, and a full-resolution crop of the
normals, where the detail does).

    python benchmarks/highres.py [--size 1024] [--split val|test] [--count 12]
        [--inputs ideal handheld] [--details guided band upsample tiles] [--views 4]
        [--checkpoint default] [--threads 1] [--json OUT.json] [--grid OUT.png]

The modes were chosen on ``--split val`` (procedural seed 4243) and are reported on
``--split test`` (seed 7919).
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import torch
from tqdm import tqdm

from nfp.app.loading import load_model, subset_config
from nfp.errors import NfpError, exit_on_error
from nfp.evaluation.protocol import as_material
from nfp.evaluation.selection import FIGURES
from nfp.io import write_png
from nfp.io.records import write_json
from nfp.io.viz import contact_sheet
from nfp.learn.data import dataset
from nfp.learn.detail import DETAILS
from nfp.learn.inference import estimate
from nfp.physics.metrics import map_rmse, render_configs, rerender
from nfp.physics.svbrdf import SVBRDF

REFERENCE = "upsample"  # the ratios' reference: the whole-sample estimate, upsampled


def material_set(split: str, size: int, count: int, inputs: str) -> tuple[Any, Any]:
    """``task=eval``'s config and its ``split`` set of ``count`` materials at ``size`` px."""
    cfg = subset_config(split, count, inputs, [f"eval.resolution={size}",
                                               f"capture.resolution={size}"])
    return cfg, dataset(cfg, split, size)


def captures(sample: dict[str, Any], inputs: str) -> tuple[Any, Any]:
    """A sample's near and far captures ``(1, 3, H, W)``, ideal or hand-held."""
    key = ("near", "far") if inputs == "ideal" else ("noisy_near", "noisy_far")
    return sample[key[0]][None], sample[key[1]][None]


def score(model: Any, split: str, size: int, count: int, inputs: str, details: list[str],
          views: int, progress: bool = True) -> list[dict[str, Any]]:
    """Per material: ``{"material", MODE: {N, D, R, S, render, seconds}}`` of each detail
    mode on ``inputs`` (``ideal`` or ``handheld``) captures at ``size`` px (``render`` is
    ``None`` with ``views=0``); a material a mode refuses gets ``"error"`` instead, and the
    others go on."""
    cfg, ds = material_set(split, size, count, inputs)
    h_near, h_far = float(cfg.capture.near), float(cfg.capture.far)
    rows = []
    for i in tqdm(range(len(ds)), desc=f"highres {inputs} {size} px", unit="material",
                  disable=not progress):
        sample = ds[i]
        gt = as_material(sample["maps"])
        near, far = captures(sample, inputs)
        configs = render_configs(views, 0, i) if views else None
        truth = rerender(gt, configs) if configs is not None else None
        row: dict[str, Any] = {"index": i, "material": ds.describe(i)}
        try:
            for detail in details:
                t = time.perf_counter()
                est = estimate(model, near, far, h_near, h_far, model.exposure_ratio,
                               detail=detail).svbrdf
                seconds = time.perf_counter() - t
                render = (None if truth is None else
                          float((rerender(est, configs) - truth).pow(2).mean().sqrt()))
                row[detail] = {**map_rmse(est, gt), "render": render, "seconds": seconds}
        except NfpError as e:  # every mode or none: the means compare the same materials
            row = {"index": i, "material": ds.describe(i), "error": str(e)}
            print(f"highres: {ds.describe(i)}: {e}")
        rows.append(row)
    return rows


def sheet(model: Any, split: str, size: int, inputs: str, details: list[str]) -> Any:
    """A contact sheet of the first material: a row of its true maps and one per mode
    (diffuse, roughness, specular, normals, and the normals' top-left quarter at full
    resolution), ``(H, W, 3)`` in [0, 1]."""
    cfg, ds = material_set(split, size, 1, inputs)
    sample = ds[0]
    near, far = captures(sample, inputs)

    def row(label: str, m: SVBRDF) -> list[tuple[str, Any]]:
        quarter = (m.n[0, :, : size // 4, : size // 4] + 1) / 2
        return [(f"{label}: diffuse", m.d[0]), ("roughness", m.r[0].expand(3, -1, -1)),
                ("specular", m.s[0]), ("normal", (m.n[0] + 1) / 2),
                ("normal, top-left crop", quarter)]

    rows = [row("truth", as_material(sample["maps"]))]
    for detail in details:
        est = estimate(model, near, far, float(cfg.capture.near), float(cfg.capture.far),
                       model.exposure_ratio, detail=detail).svbrdf
        rows.append(row(detail, est))
    return contact_sheet([[(name, t.permute(1, 2, 0).clamp(0, 1).numpy()) for name, t in r]
                          for r in rows])


def means(rows: list[dict[str, Any]], detail: str) -> dict[str, float | None]:
    """The mean of each figure over the materials every mode scored (``None`` where it was
    not measured) and of the seconds."""
    scored = [r[detail] for r in rows if "error" not in r]
    keys = [*FIGURES[:4], "render", "seconds"]
    return {k: (None if not scored or scored[0][k] is None else
                statistics.fmean(r[k] for r in scored)) for k in keys}


def table(rows: list[dict[str, Any]], details: list[str]) -> str:
    """Markdown: each mode's mean figures, its ratio to :data:`REFERENCE` in brackets."""
    keys = [*FIGURES[:4], "render"]
    ref = means(rows, REFERENCE) if REFERENCE in details else None
    lines = ["| detail | " + " | ".join(keys) + " | s per material |",
             "|---" * (len(keys) + 2) + "|"]
    for detail in details:
        m = means(rows, detail)
        cells = []
        for k in keys:
            if m[k] is None:
                cells.append("-")
            elif ref is None or detail == REFERENCE or not ref[k]:
                cells.append(f"{m[k]:.4f}")
            else:
                cells.append(f"{m[k]:.4f} ({m[k] / ref[k]:.3f})")
        seconds = "-" if m["seconds"] is None else f"{m['seconds']:.1f}"
        lines.append(f"| {detail} | " + " | ".join(cells) + f" | {seconds} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=1024, help="material px per side")
    ap.add_argument("--split", choices=("test", "val"), default="val")
    ap.add_argument("--count", type=int, default=12, help="materials (the first COUNT)")
    ap.add_argument("--inputs", nargs="+", choices=("ideal", "handheld"),
                    default=["ideal", "handheld"])
    ap.add_argument("--details", nargs="+", choices=DETAILS, default=list(DETAILS))
    ap.add_argument("--views", type=int, default=4, help="re-rendering views (0: none)")
    ap.add_argument("--checkpoint", default="default", help="a bundle name or folder")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--json", help="write every material's figures here")
    ap.add_argument("--grid", help="draw the first material's maps by each mode here (PNG)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = load_model(args.checkpoint)
    record: dict[str, Any] = {"args": vars(args), "rows": {}}
    for inputs in args.inputs:
        rows = score(model, args.split, args.size, args.count, inputs, args.details,
                     args.views)
        record["rows"][inputs] = rows
        done = sum("error" not in r for r in rows)
        print(f"\n{args.checkpoint}, {inputs} inputs, {done} of the first {len(rows)} {args.split} "
              f"materials at {args.size} px (ratios to {REFERENCE}; re-rendering over "
              f"{args.views} views)\n")
        print(table(rows, args.details))
    if args.json:
        write_json(args.json, record)
    if args.grid:
        write_png(args.grid, sheet(model, args.split, args.size, args.inputs[0],
                                   args.details), bits=8)
        print(f"\n{args.grid}: the first material's maps, true and by each mode")


if __name__ == "__main__":
    exit_on_error("highres", main)
