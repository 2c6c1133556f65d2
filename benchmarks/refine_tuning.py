"""Tune test-time refiners on validation materials; measure the chosen ones on a test set.

    python benchmarks/refine_tuning.py --count 5 --inputs ideal \
        '{"name": "maps"}' '{"name": "network", "lr": 3e-4}' [--override KEY=VALUE ...]

Each argument is a refiner config (``conf/refiner/NAME.yaml`` keys; unspecified ones keep
the file's values). The materials are ``--count`` of the run config's validation split
from ``--start``, with ``--inputs`` ideal or hand-held captures; ``--split test``
measures on the test set instead (the metrics and seeds of ``task=eval``). Validation
materials are ``data.val_sources`` (procedural seed 4243: never the test materials).
Prints the unrefined estimate's mean per-map and re-rendering RMSE, each refiner's
relative to them, its data term after/before and its seconds per material, and
(``--json``) writes the per-material rows. ``--judge A.json B.json ...`` (one file per
validation set: procedural and files, ideal and hand-held) gives each refiner's verdict
under the shipping rule against no refinement (:mod:`nfp.evaluation.selection`).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from nfp import registry
from nfp.app.loading import compose_config, configured, load_model
from nfp.errors import InputError, exit_on_error
from nfp.evaluation.protocol import as_material
from nfp.evaluation.selection import MAX_WORSE, report
from nfp.learn import refinement
from nfp.learn.data import dataset
from nfp.learn.inference import estimate

KEYS = ("N", "D", "R", "S", "render_rmse")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("refiners", nargs="*", help="refiner configs as JSON objects")
    ap.add_argument("--count", type=int, default=5, help="materials")
    ap.add_argument("--start", type=int, default=0, help="index of the first material")
    ap.add_argument("--split", choices=("val", "test"), default="val",
                    help="test: measure the chosen refiners (tune on val only)")
    ap.add_argument("--inputs", choices=("ideal", "handheld"), default="ideal")
    ap.add_argument("--checkpoint", default="default")
    ap.add_argument("--json", help="write the per-material scores here")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (1 on a shared machine: OpenMP threads spin)")
    ap.add_argument("--override", action="append", default=[],
                    help="a config override (repeatable), e.g. data.val_sources=[...]")
    ap.add_argument("--summarise", help="only print the summary of a --json file")
    ap.add_argument("--judge", nargs="+", type=Path, metavar="JSON",
                    help="--json files (one per validation set): the shipping rule's verdict "
                         "of each refiner against none over all of them")
    ap.add_argument("--max-worse", type=float, default=MAX_WORSE,
                    help="--judge's tolerance per figure (default 0.03)")
    args = ap.parse_args()
    if args.summarise:
        with open(args.summarise) as f:
            saved = json.load(f)
        print(f"{len(saved.pop('materials'))} materials")
        summarise(saved)
        return
    if args.judge:
        print(report({p.stem: means(read_scores(p)) for p in args.judge}, "none",
                     args.max_worse))
        return
    torch.set_num_threads(args.threads)
    cfg = compose_config(["task=eval", *args.override])
    ds = dataset(cfg, args.split, int(cfg.eval.resolution), args.start + args.count)
    indices = range(args.start, len(ds))
    model = load_model(args.checkpoint)
    metrics = [registry.build("metric", {"name": n}) for n in ("map_rmse", "render_rmse")]
    facts = refinement.CaptureFacts.from_config(cfg)
    specs = [json.loads(r) for r in args.refiners]
    nodes = [configured(**s) for s in specs]
    scores: dict[str, list[dict[str, float]]] = {"none": []}
    for i in indices:
        sample = ds[i]
        gt = as_material(sample["maps"])
        pick = ("near", "far") if args.inputs == "ideal" else ("noisy_near", "noisy_far")
        near, far = (sample[k][None] for k in pick)
        est = estimate(model, near, far, facts.h_near, facts.h_far, facts.exposure_ratio)

        def score(m: object, index: int = i, truth: object = gt) -> dict[str, float]:
            row: dict[str, float] = {}
            for metric in metrics:
                row.update(metric(m, truth, index))
            return row

        scores["none"].append(score(est.svbrdf))
        for spec, node in zip(specs, nodes, strict=True):
            t = time.perf_counter()
            out = refinement.build(node)(model, near, far, facts, est)
            seconds = time.perf_counter() - t
            rep = out.report
            scores.setdefault(json.dumps(spec), []).append(
                {**score(out.svbrdf), "data": rep["data_after"] / rep["data_before"],
                 "s": seconds, "iterations": rep.get("iterations", 0)})
        print(f"{i}: {ds.describe(i)}", flush=True)
        if args.json:  # after every material: a run cut short keeps what it measured
            with open(args.json, "w") as f:
                json.dump({"materials": [ds.describe(k) for k in indices[: i - args.start + 1]],
                           **scores}, f, indent=1)
    summarise(scores)


def read_scores(path: Path) -> dict[str, list[dict[str, float]]]:
    """The per-material scores of a ``--json`` file, by refiner label (``none`` first).

    Raises:
        InputError: naming the file, when it is not such a file.
    """
    try:
        saved = json.loads(Path(path).read_text())
        if not isinstance(saved, dict) or not isinstance(saved.pop("materials", None), list):
            raise ValueError("no 'materials' list")
        if "none" not in saved or not all(isinstance(r, list) and r for r in saved.values()):
            raise ValueError("no 'none' rows")
    except (OSError, ValueError) as exc:
        raise InputError(path, f"is not a refine_tuning.py --json file ({exc})") from None
    return saved


def mean_of(rows: list[dict[str, float]], keys: tuple[str, ...] = KEYS) -> dict[str, float]:
    """The mean of each of ``keys`` over the per-material ``rows``."""
    return {k: sum(r[k] for r in rows) / len(rows) for k in keys}


def means(scores: dict[str, list[dict[str, float]]]) -> dict[str, dict[str, float]]:
    """Each refiner's mean of each figure over the materials."""
    return {label: mean_of(rows) for label, rows in scores.items()}


def summarise(scores: dict[str, list[dict[str, float]]]) -> None:
    """Print the unrefined means and each refiner's relative to them."""
    base = mean_of(scores["none"])
    print("unrefined: " + " ".join(f"{k}={base[k]:.4f}" for k in KEYS))
    for label, rows in scores.items():
        if label == "none":
            continue
        mean = mean_of(rows, (*KEYS, "data", "s"))
        rel = " ".join(f"{k}={mean[k] / base[k]:.3f}x" for k in KEYS)
        print(f"{rel} data={mean['data']:.3f}x s={mean['s']:.1f} {label}")
        print("  absolute: " + " ".join(f"{k}={mean[k]:.4f}" for k in KEYS))


if __name__ == "__main__":
    exit_on_error("refine_tuning", main)
