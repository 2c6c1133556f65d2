"""Measured shot heights on simulated phone pairs: the real-capture path, end to end.

For each of the first ``--count`` materials of a test set, its hand-held shot positions
(the draws ``task=eval`` uses, CONVENTIONS section 5) become two phone photos
(:func:`nfp.testing.simulate.handheld_photos`: 8-bit JPEG, sensor noise, a far photo
framed by a pinhole camera zoomed so the sample fills ``--frame`` of it, the EXIF
exposure and 35-mm equivalent focal lengths). Each pair goes through the steps of
``task=infer`` that make the maps (decode, registration, the material square, the
heights of :func:`nfp.app.tasks.infer.pair_heights`, ``estimate()`` with its default
symmetries and fill; not the photo checks or a refiner) with ``infer.heights=auto``
(measured), ``declared`` (the nominal 2.414 and 10), and ``far`` (the measured far height
with the declared near one, for comparison). The maps are scored against the truth with
``task=eval``'s metrics; ideal positions are the reference. Prints the figures, their
ratios to the ideal ones, and the heights' errors; ``--json`` keeps every pair. The
simulated far camera's focal length is the one its EXIF records, so a measured far
height is exact here and a measured near one carries the rounding of the near focal
length to whole millimetres: the errors printed are the simulation's, not an accuracy
figure for real photos.

    python benchmarks/measured_heights.py [--count 10] [--frame 0.6] [--drift 0]
        [--registrar true|config] [--checkpoint default] [--threads 1] [--json OUT.json]
        [--set data=deschaintre_split --set data.root=DIR] [--set registration=auto]

``--registrar true`` (the default) registers each pair with the simulator's own
homography, so that the heights and the maps are measured on every material;
``config`` uses the configured registration plugin (SIFT finds too few matches on many
of these rendered pairs, whose near photo is lit far less evenly than the far one; a
pair it cannot register is reported and left out).

``--drift D``: the far photo's exposure is off its EXIF record by up to +-D (the
simulator's default elsewhere is 0.2); 0 leaves the heights as the only unknown.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf
from tqdm import tqdm

from nfp import registry
from nfp.app.loading import load_model, subset_config
from nfp.app.tasks.infer import pair_heights
from nfp.capture.pairs import align, measured_kl
from nfp.capture.quality import quality_config
from nfp.capture.registration import Registration
from nfp.errors import NfpError, exit_on_error
from nfp.evaluation.protocol import as_material
from nfp.evaluation.selection import FIGURES, ratio_cells
from nfp.evaluation.selection import HANDHELD_CRITERION as CRITERION
from nfp.io import atomic_write
from nfp.io.photos import exposure_ratio, load_photo
from nfp.learn.data import dataset
from nfp.learn.inference import estimate
from nfp.testing.simulate import MAX_FAR_SHARE, handheld_photos

# auto / declared: infer.heights; far: the measured far height with the declared near one
MODES = ("auto", "far", "declared")


def known(H: np.ndarray) -> Callable[[np.ndarray, np.ndarray], Registration]:
    """A registrar that returns the homography ``H`` ``(3, 3)`` (far -> near pixels)."""
    return lambda near, far: Registration(H, "true", 10**6, 0.0)


def run(checkpoint: str, count: int, frame: float, drift: float, overrides: list[str],
        true_homography: bool = True, split: str = "test") -> list[dict[str, Any]]:
    """One row per material, input kind and heights mode: figures, heights, failures."""
    model = load_model(checkpoint)
    cfg = subset_config(split, count, "handheld", overrides)
    ds = dataset(cfg, split, int(cfg.eval.resolution))
    metrics = [registry.build("metric", node)
               for node in OmegaConf.to_container(cfg.metrics, resolve=True).values()]
    registrar, q = registry.build("registration", cfg.registration), quality_config(cfg)
    nominal = (float(cfg.capture.near), float(cfg.capture.far))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in tqdm(range(len(ds)), desc="measured heights", unit="material"):
            sample = ds[i]
            gt = as_material(sample["maps"])
            true = sample["noisy_positions"]
            for inputs in ("ideal", "handheld"):
                pos = (torch.tensor([[0.0, 0.0, nominal[0]], [0.0, 0.0, nominal[1]]])
                       if inputs == "ideal" else true)
                z_n, z_f = float(pos[0, 2]), float(pos[1, 2])
                base = {"index": i, "material": ds.describe(i), "inputs": inputs,
                        "true": [z_n, z_f]}
                try:
                    sim = handheld_photos(gt, *nominal, seed=i, lamp_intensity=float(
                        cfg.capture.lamp_intensity), near_position=tuple(pos[0].tolist()),
                        far_position=tuple(pos[1].tolist()), zoom=frame * z_f / z_n,
                        exposure_drift=drift)
                    folder = Path(tmp) / f"{i}-{inputs}"
                    folder.mkdir()
                    near, far = (load_photo(p) for p in sim.save(folder))
                    pair = align(near, far, known(sim.H) if true_homography else registrar,
                                 int(cfg.capture.resolution), q)
                    ratio, _ = exposure_ratio(near, far)
                    kl = measured_kl(pair.near, pair.far, clip_level=q.clip_level)
                except NfpError as e:  # one failing pair does not lose the others
                    rows += [{**base, "mode": m, "error": str(e)} for m in MODES]
                    continue
                for mode in MODES:
                    cfg.infer.heights = "auto" if mode == "far" else mode
                    h = pair_heights(cfg, near, far, pair, ratio, kl, q)
                    used = (nominal[0] if mode == "far" else h.near, h.far)
                    est = estimate(model, pair.near, pair.far, *used, ratio).svbrdf
                    row = {**base, "mode": mode, "used": list(used), "source": h.source}
                    for metric in metrics:
                        row.update(metric(est, gt, i))
                    rows.append(row)
    return rows


def summary(rows: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Mean figures per ``inputs/mode`` over the materials every one of them scored."""
    failed = {r["index"] for r in rows if "error" in r}
    kept = [r for r in rows if r["index"] not in failed]
    out: dict[str, dict[str, float]] = {}
    for key in sorted({(r["inputs"], r["mode"]) for r in kept}):
        group = [r for r in kept if (r["inputs"], r["mode"]) == key]
        cell = {k: statistics.fmean(r[k] for r in group) for k in FIGURES}
        cell["count"] = len(group)
        # the far height's relative error, median over the pairs
        cell["far_error"] = statistics.median(abs(r["used"][1] / r["true"][1] - 1)
                                              for r in group)
        cell["near_error"] = statistics.median(abs(r["used"][0] / r["true"][0] - 1)
                                               for r in group)
        out["/".join(key)] = cell
    return out


def table(cells: dict[str, dict[str, float]]) -> str:
    """Markdown: figures per inputs/mode, hand-held ones with their ratio to ideal."""
    lines = ["| inputs / heights | " + " | ".join(FIGURES)
             + " | far height error | near | materials |", "|---" * (len(FIGURES) + 4) + "|"]
    for key, cell in cells.items():
        ideal = cells.get(f"ideal/{key.split('/')[1]}")
        parts = ratio_cells(cell, ideal if key.startswith("handheld") else None)
        lines.append(f"| {key} | " + " | ".join(parts)
                     + f" | {cell['far_error']:.1%} | {cell['near_error']:.1%} | {cell['count']} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", default="default", help="a bundle name or folder")
    ap.add_argument("--split", choices=("test", "val"), default="test")
    ap.add_argument("--count", type=int, default=10, help="materials (the first COUNT)")
    ap.add_argument("--frame", type=float, default=0.6,
                    help="the share of the far photo's side the sample fills")
    ap.add_argument("--drift", type=float, default=0.0,
                    help="the far exposure's error against its EXIF record (+-)")
    ap.add_argument("--registrar", choices=("true", "config"), default="true",
                    help="the simulator's homography, or the configured registration")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override (repeatable), e.g. the test set's data")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--json", help="write every pair's figures here")
    args = ap.parse_args()
    if not 0 < args.frame <= MAX_FAR_SHARE:
        raise NfpError(f"--frame must be in (0, {MAX_FAR_SHARE}], got {args.frame}")
    torch.set_num_threads(args.threads)
    rows = run(args.checkpoint, args.count, args.frame, args.drift, args.set,
               args.registrar == "true", args.split)
    for r in rows:
        if "error" in r and r["mode"] == MODES[0]:
            print(f"measured_heights: {r['material']} ({r['inputs']}): {r['error']}")
    cells = summary(rows)
    if not cells:
        raise NfpError("every pair failed")
    print(f"{args.checkpoint}, simulated phone pairs of the first {args.count} {args.split} "
          f"materials ({' '.join(args.set) or 'the configured set'}); the sample fills "
          f"{args.frame:g} of the far photo, far exposure drift +-{args.drift:g}, registered "
          f"by {'the true homography' if args.registrar == 'true' else 'the plugin'}; "
          "hand-held "
          f"ratios to ideal in brackets, over {CRITERION} in bold\n")
    print(table(cells))
    if args.json:
        with atomic_write(args.json) as tmp:
            tmp.write_text(json.dumps({"args": vars(args), "summary": cells, "rows": rows},
                                      indent=1))


if __name__ == "__main__":
    exit_on_error("measured_heights", main)
