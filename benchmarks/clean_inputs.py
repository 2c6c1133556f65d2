"""Does a model leave clean inputs alone? Issue 12's two criteria on clean captures.

1. Constancy: constant materials (flat normals) whose near centre clips, estimated from
   their 8-bit ideal captures; each map's mean per-pixel RMS deviation from its own mean,
   inside the clipped disc and outside it (the criterion: all below 0.02).
2. Denoiser change: ideal captures of the first ``--count`` procedural validation
   materials (128 px, as the test takes them) through the denoiser; the relative change
   of each (mean absolute difference over the mean; the criterion: below 10 %).

It prints both tables, and writes ``--json`` and a picture ``--png``: per constant
material its estimated normal, diffuse, roughness and specular maps, then the near
capture, the denoised near, the far capture and the denoised far (both far images x3).

    python benchmarks/clean_inputs.py [--checkpoint default] [--symmetries K] [--fill F]
        [--json OUT.json] [--png OUT.png]

``--fill clipped`` measures the network's own maps (with the clipped fill): the default,
``uniform``, gives a capture a constant explains that constant (:mod:`nfp.learn.uniform`).
"""

from __future__ import annotations

import argparse
import json

import torch
from torch import Tensor

from nfp.app.loading import compose_config, load_model
from nfp.errors import exit_on_error
from nfp.evaluation.clean_inputs import (
    CONSTANCY_RMSE,
    CONSTANTS,
    DENOISER_CHANGE,
    Constancy,
    constancy,
    denoiser_change,
)
from nfp.io import atomic_write
from nfp.io.images import write_png
from nfp.learn.data import dataset
from nfp.learn.fill import DEFAULT_FILL, FILLS
from nfp.learn.inference import DEFAULT_SYMMETRIES

MAPS = ("normal", "diffuse", "roughness", "specular")


def picture_row(c: Constancy) -> Tensor:
    """``(3, H, 8 W)``: the four maps, then the captures beside their denoised images
    (sRGB; the far images x3 so that they can be seen)."""
    m, e = c.estimate.svbrdf, c.estimate
    panels = [(m.n + 1) / 2, m.d, m.r.expand(-1, 3, -1, -1), m.s]
    shots = [c.near, e.near, 3 * c.far, 3 * e.far]
    panels += [t.clamp(0, 1) ** (1 / 2.2) for t in shots]
    return torch.cat([p[0].clamp(0, 1) for p in panels], dim=2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", default="default", help="a bundle name or folder")
    ap.add_argument("--count", type=int, default=4, help="validation materials (denoiser)")
    ap.add_argument("--symmetries", type=int, default=DEFAULT_SYMMETRIES,
                    help="symmetries the constancy estimates average (default: every entry "
                         f"point's, {DEFAULT_SYMMETRIES})")
    ap.add_argument("--fill", choices=FILLS, default=DEFAULT_FILL,
                    help=f"infer.fill of the constancy estimates (default {DEFAULT_FILL})")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", help="write the measurements here")
    ap.add_argument("--png", help="write the picture here")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = load_model(args.checkpoint)
    print(f"constancy ({args.checkpoint}, {args.symmetries} symmetries, fill={args.fill}): "
          "mean RMS deviation "
          f"from the map's mean, inside / outside the clipped disc "
          f"(criterion < {CONSTANCY_RMSE})\n")
    print("| d, r, s | disc px | " + " | ".join(MAPS) + " | passed |\n" + "|---" * 7 + "|")
    rows = [constancy(model, *c, symmetries=args.symmetries, fill=args.fill) for c in CONSTANTS]
    for c in rows:
        cells = " | ".join(f"{c.inside[k]:.4f} / {c.outside[k]:.4f}" for k in MAPS)
        print(f"| {', '.join(map(str, c.material))} | {c.disc_px} | {cells} | {c.passed} |")
    ds = dataset(compose_config(["task=eval"]), "val", 128, args.count)
    changes = [denoiser_change(model, ds[i]["near"][None], ds[i]["far"][None])
               for i in range(len(ds))]
    print(f"\ndenoiser change of ideal captures (criterion < {DENOISER_CHANGE:.0%})\n")
    print("| validation material | near | far |\n|---|---|---|")
    for i, (cn, cf) in enumerate(changes):
        print(f"| {i} | {cn:.1%} | {cf:.1%} |")
    worst = max(max(c) for c in changes)
    print(f"| **worst of both** | {worst:.1%} | |")
    if args.json:
        with atomic_write(args.json) as tmp:
            tmp.write_text(json.dumps({
                "checkpoint": args.checkpoint,
                "symmetries": args.symmetries,
                "fill": args.fill,
                "constancy": [{"material": c.material, "disc_px": c.disc_px,
                               "inside": c.inside, "outside": c.outside, "passed": c.passed}
                              for c in rows],
                "denoiser_change": [{"near": cn, "far": cf} for cn, cf in changes],
                "denoiser_passed": worst < DENOISER_CHANGE}, indent=1))
    if args.png:
        write_png(args.png, torch.cat([picture_row(c) for c in rows], dim=1), bits=8)
        print(f"\npicture: {args.png}")


if __name__ == "__main__":
    exit_on_error("clean_inputs", main)
