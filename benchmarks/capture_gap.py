"""How much a hand-held phone capture costs: maps from perturbed photos vs the ideal pair.

For each material (centre crops of a Deschaintre-format folder), the same model runs
(a) on the ideal rendered near/far pair and (b) on simulated phone photos of it
(:mod:`nfp.testing.simulate`: the far shot re-framed by a random homography on a table,
auto-exposed, noisy, JPEG) through the real-capture path: decode, register, cut the
material square, resample, estimate. The gap is the RMSE between (a) and (b); both are
also scored against the true maps.

    python benchmarks/capture_gap.py --data ../shared/data/deschaintre2018 --count 10 \
        [--refiner maps]

``--photo-size N`` renders the photos from the material resampled to N px (the same
sample, more pixels across it, as a phone photo has); the estimate is still made at 256 px.
``--refiner NAME`` refines both estimates as ``refiner=NAME`` does (``conf/refiner/NAME.yaml``),
each with its own capture facts (the phone pair's measured exposure ratio).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import torch

from nfp import registry
from nfp.app.loading import configured, group_config, load_model
from nfp.capture.pairs import align
from nfp.capture.quality import QualityConfig
from nfp.errors import InputError, exit_on_error
from nfp.evaluation.protocol import markdown_table, summarise
from nfp.io import atomic_write, load_deschaintre
from nfp.io.photos import exposure_ratio, load_photo
from nfp.learn import refinement
from nfp.learn.data import quantize, split_files
from nfp.learn.inference import estimate
from nfp.learn.model import DEFAULT_MODEL
from nfp.physics.metrics import map_rmse
from nfp.physics.render import capture_pair
from nfp.physics.svbrdf import SVBRDF
from nfp.plugins import discover
from nfp.testing.simulate import handheld_photos

MAPS = ("N", "D", "R", "S")
SIZE = 256  # px of the test crops and of the estimate


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default="../shared/data/deschaintre2018")
    ap.add_argument("--checkpoint", default=str(DEFAULT_MODEL))
    ap.add_argument("--count", type=int, default=12)
    ap.add_argument("--part", default="test", choices=["all", "train", "test"],
                    help="which files of the folder (the default model trained on 'train')")
    ap.add_argument("--near", type=float, default=2.414)
    ap.add_argument("--far", type=float, default=10.0)
    ap.add_argument("--registration", default="sift")
    ap.add_argument("--refiner", default="none", help="refine both estimates (refiner=NAME)")
    ap.add_argument("--photo-size", type=int, default=SIZE,
                    help="pixels across the material in the photos (a phone has thousands)")
    ap.add_argument("--out", default="capture_gap.json")
    args = ap.parse_args(argv)
    if args.photo_size < 64:
        ap.error(f"--photo-size must be at least 64 px, got {args.photo_size}")
    discover()
    for kind in ("refiner", "registration"):  # an unknown name: one line listing the known
        registry.get(kind, getattr(args, kind))
    model = load_model(args.checkpoint)
    refiner = refinement.build(configured(args.refiner))

    def maps(near: torch.Tensor, far: torch.Tensor, ratio: float = 1.0) -> SVBRDF:
        """The (refined) estimate of a linear pair ``(1, 3, H, W)``."""
        est = estimate(model, near, far, args.near, args.far, ratio)
        facts = refinement.CaptureFacts(args.near, args.far, ratio)
        return refinement.refined_estimate(refiner, model, near, far, facts, est)[0].svbrdf

    registrar = registry.build("registration", group_config("registration", args.registration))
    files = split_files(sorted(Path(args.data).glob("*.png")), args.part, 4)[: args.count]
    if not files:
        raise InputError(args.data, f"has no .png materials (part {args.part})")
    rows, failed = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for i, f in enumerate(files):
            truth = load_deschaintre(f).center_crop(SIZE)
            near, far = (quantize(t, 2.2, 8) for t in capture_pair(truth, args.near, args.far))
            ideal = maps(near, far)
            folder = Path(tmp) / str(i)
            folder.mkdir()
            shot = truth if args.photo_size == SIZE else truth.resize(args.photo_size)
            photos = handheld_photos(shot, args.near, args.far, seed=i).save(folder)
            t0 = time.perf_counter()
            try:
                pn, pf = (load_photo(p) for p in photos)
                pair = align(pn, pf, registrar, SIZE, QualityConfig())
            except Exception as e:  # report, go on with the others
                failed[f.name] = str(e)
                continue
            ratio, _ = exposure_ratio(pn, pf)
            phone = maps(pair.near, pair.far, ratio)
            row = {"material": f.name, "seconds": time.perf_counter() - t0}
            row |= {f"gap_{k}": v for k, v in map_rmse(phone, ideal).items()}
            row |= {f"ideal_{k}": v for k, v in map_rmse(ideal, truth).items()}
            row |= {f"phone_{k}": v for k, v in map_rmse(phone, truth).items()}
            rows.append(row)
            print(f"[{i + 1}/{len(files)}] {f.name[:40]}: gap "
                  + " ".join(f"{k}={row[f'gap_{k}']:.4f}" for k in MAPS), flush=True)
    keys = [f"{p}_{k}" for p in ("gap", "ideal", "phone") for k in MAPS]
    mean = summarise(rows, keys)
    table = markdown_table(["", *MAPS], [[label, *(mean[f"{p}_{k}"] for k in MAPS)] for p, label in
                                         (("gap", "phone vs ideal (gap)"),
                                          ("ideal", "ideal pair vs truth"),
                                          ("phone", "phone photos vs truth"))])
    print(f"\n{len(rows)} materials, {len(failed)} failed to register\n{table}")
    with atomic_write(Path(args.out)) as tmp_out:
        tmp_out.write_text(json.dumps({"mean": mean, "rows": rows, "failed": failed,
                                       "checkpoint": args.checkpoint,
                                       "refiner": args.refiner,
                                       "photo_size": args.photo_size,
                                       "torch": torch.__version__}, indent=2))


if __name__ == "__main__":
    exit_on_error("capture_gap", main)
