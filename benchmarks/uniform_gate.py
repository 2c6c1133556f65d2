"""Which captures does ``infer.fill=uniform`` take for a uniform sample's, and how well does it
fit those? The gate of :mod:`nfp.learn.uniform`, measured.

1. **Textured captures** (``--count`` procedural validation materials, and with
   ``--deschaintre DIR`` the held-out Deschaintre files, ideal and hand-held): each
   pair's radial deviation (the larger of its photos'), its fit's residual where the
   radial test lets it through (``fitted``: RMSE, its structured part, and the part the
   two photos' residuals share), and whether it was taken as uniform (it should never be).
2. **Constant materials** (:data:`nfp.evaluation.clean_inputs.CONSTANTS`, 256 px 8-bit,
   ideal and ``--draws`` seeded hand-held captures each, CONVENTIONS section 5): the
   same, and the fit's errors (the largest channel's) and time.

It prints both tables and writes ``--json``, and ``--png`` a picture: per row a capture
pair and what the fit makes of it (the near photo, the fitted constant's re-rendering,
10x their difference; the same for the far photo, x3), for each constant material's ideal
capture and first hand-held draw, then the first procedural validation materials (fitted
whatever the radial test says), so the structure a constant misses can be seen.

    python benchmarks/uniform_gate.py [--count 24] [--deschaintre ../shared/data/deschaintre2018]
        [--draws 3] [--fit-all] [--threads 1] [--json OUT.json] [--png OUT.png]

``--fit-all`` fits every textured pair, whatever the radial test says: the fit's own gate,
measured where the radial test would have stopped the pair.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Iterator
from functools import cache
from typing import Any

import torch
from torch import Tensor

from nfp import plugins
from nfp.app.loading import compose_config, subset_config
from nfp.errors import exit_on_error
from nfp.evaluation.clean_inputs import CONSTANTS
from nfp.evaluation.testset import dataset
from nfp.io import atomic_write
from nfp.io.images import write_png
from nfp.learn.data import quantize
from nfp.learn.uniform import (
    MAX_RADIAL,
    MAX_RESIDUAL,
    MAX_SHARED,
    Position,
    fit_uniform,
    radial_deviation,
)
from nfp.physics.render import DEFAULT_LAMP_INTENSITY, capture_pair, colocated
from nfp.physics.svbrdf import SVBRDF
from nfp.registry import build


@cache
def threshold() -> float:
    """The configured relation's over-exposure threshold (CONVENTIONS section 4), which
    :func:`nfp.learn.inference.estimate` gives the fit."""
    return float(compose_config([]).relation.threshold)


def gate(near: Tensor, far: Tensor, h_near: float, h_far: float, pretest: bool = True
         ) -> dict[str, Any]:
    """The gate's measurements of one pair ``(3, H, W)`` (``pretest=False``: the fit
    whatever the radial test says)."""
    t = time.perf_counter()
    (fit,) = fit_uniform(near[None], far[None], h_near, h_far, threshold(), pretest=pretest)
    res = None if fit is None else fit.residual
    return {"radial": max(radial_deviation(near), radial_deviation(far)),
            "residual": None if res is None else res.rmse,
            "structured": None if res is None else res.structured,
            "shared": None if res is None else res.shared,
            "uniform": fit is not None and fit.uniform, "seconds": time.perf_counter() - t,
            "fit": None if fit is None else fit.to_json()}


def textured(split: str, count: int, overrides: list[str], pretest: bool
             ) -> dict[str, list[dict[str, Any]]]:
    """:func:`gate` on the ideal and hand-held captures of a split's first materials."""
    out = {}
    for inputs in ("ideal", "handheld"):
        cfg = subset_config(split, count, inputs, overrides)
        ds = dataset(cfg, split, int(cfg.eval.resolution))
        keys = ("near", "far") if inputs == "ideal" else ("noisy_near", "noisy_far")
        out[inputs] = [{"material": ds.describe(i),
                        **gate(*(ds[i][k] for k in keys), cfg.capture.near, cfg.capture.far,
                               pretest)}
                       for i in range(len(ds))]
    return out


def constant_pairs(draws: int, h_near: float, h_far: float
                   ) -> Iterator[tuple[tuple[Any, float, float], str, Tensor, Tensor,
                                       tuple[Position, Position]]]:
    """Per constant material: its ideal 8-bit capture pair ``(3, 256, 256)`` each, then
    ``draws`` seeded hand-held ones (CONVENTIONS section 5), with the capture's name and
    the flash positions it was taken from."""
    noise, gen = build("noise", {"name": "handheld"}), torch.Generator().manual_seed(0)
    for material in CONSTANTS:
        m = SVBRDF.constant(*material, size=256)
        shots = [("ideal", *capture_pair(m, h_near, h_far, DEFAULT_LAMP_INTENSITY),
                  ((0.0, 0.0, h_near), (0.0, 0.0, h_far)))]
        for k in range(draws):
            cap = noise(m, h_near, h_far, DEFAULT_LAMP_INTENSITY, gen)
            shots.append((f"handheld {k}", cap.near, cap.far,
                          (tuple(cap.near_position[0].tolist()),
                           tuple(cap.far_position[0].tolist()))))
        for name, near, far, positions in shots:
            yield material, name, quantize(near, 2.2, 8)[0], quantize(far, 2.2, 8)[0], positions


def constants(draws: int, h_near: float, h_far: float) -> list[dict[str, Any]]:
    """:func:`gate` on :func:`constant_pairs`, with the fit's largest errors."""
    rows = []
    for (d, r, s), name, near, far, positions in constant_pairs(draws, h_near, h_far):
        got = gate(near, far, h_near, h_far)
        fit = got["fit"]
        if fit is not None:
            truth = {"d": torch.tensor(d).expand(3), "s": torch.tensor(s).expand(3)}
            got["error"] = {
                **{k: float((torch.tensor(fit[k]) - v).abs().max()) for k, v in truth.items()},
                "r": abs(fit["r"] - r),
                "height": max(abs(f[2] - p[2]) for f, p in
                              zip(fit["positions"], positions, strict=True))}
        rows.append({"material": [d, r, s], "capture": name, **got})
    return rows


def picture_row(near: Tensor, far: Tensor, h_near: float, h_far: float) -> Tensor:
    """``(3, H, 6 W)``: each photo ``(3, H, W)`` (the far one x3), the re-rendering of the
    constant fitted to the pair, and 10x their absolute difference, all sRGB."""
    (fit,) = fit_uniform(near[None], far[None], h_near, h_far, threshold(), pretest=False)
    _, h, w = near.shape
    maps = fit.svbrdf(h, w)
    panels = []
    for photo, position, gain in ((near, fit.positions[0], 1.0), (far, fit.positions[1], 3.0)):
        again = colocated(maps, position, DEFAULT_LAMP_INTENSITY)[0].clamp(0, 1)
        encoded = [(t * gain).clamp(0, 1) ** (1 / 2.2) for t in (photo, again)]
        panels += [*encoded, (10 * (encoded[0] - encoded[1]).abs()).clamp(0, 1)]
    return torch.cat(panels, dim=2)


def picture(draws: int, count: int, h_near: float, h_far: float) -> Tensor:
    """The rows of :func:`picture_row` (module docstring), ``(3, rows H, 6 W)``."""
    rows = [picture_row(near, far, h_near, h_far)
            for _, _, near, far, _ in constant_pairs(draws, h_near, h_far)]
    cfg = subset_config("val", count, "ideal", [])
    ds = dataset(cfg, "val", int(cfg.eval.resolution))
    rows += [picture_row(ds[i]["near"], ds[i]["far"], h_near, h_far) for i in range(len(ds))]
    return torch.cat(rows, dim=1)


def fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.4f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--count", type=int, default=24, help="procedural validation materials")
    ap.add_argument("--deschaintre", help="also the held-out Deschaintre files in this folder")
    ap.add_argument("--draws", type=int, default=3, help="hand-held captures per constant")
    ap.add_argument("--fit-all", action="store_true",
                    help="fit every textured pair, past the radial test too (the second "
                         "stage on its own)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", help="write the measurements here")
    ap.add_argument("--png", help="write the picture here")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    plugins.discover()  # the hand-held noise model
    pretest = not args.fit_all
    sets = {"procedural val": textured("val", args.count, [], pretest)}
    if args.deschaintre:
        sets["Deschaintre test"] = textured("test", 10, ["data=deschaintre_split",
                                                         f"data.root={args.deschaintre}"],
                                            pretest)
    print(f"textured captures (radial test <= {MAX_RADIAL}, then residual <= {MAX_RESIDUAL}, "
          f"or its structure <= {MAX_RESIDUAL} and its shared part <= {MAX_SHARED})\n")
    print("| set | inputs | pairs | fitted | taken as uniform | least radial "
          "| least residual | least structured | least shared |\n" + "|---" * 9 + "|")
    for name, by_inputs in sets.items():
        for inputs, rows in by_inputs.items():
            fitted = [r for r in rows if r["residual"] is not None]
            least = {k: fmt(min((r[k] for r in fitted), default=None))
                     for k in ("residual", "structured", "shared")}
            print(f"| {name} | {inputs} | {len(rows)} | {len(fitted)} | "
                  f"{sum(r['uniform'] for r in rows)} | {fmt(min(r['radial'] for r in rows))} | "
                  f"{least['residual']} | {least['structured']} | {least['shared']} |")
    rows = constants(args.draws, 2.414, 10.0)
    print("\nconstant materials (errors: the largest channel's; height: the worse shot's)\n")
    print("| d, r, s | capture | radial | residual | structured | shared | uniform | d err "
          "| r err | s err | height err | s |\n" + "|---" * 12 + "|")
    for r in rows:
        e = r.get("error", {})
        print(f"| {', '.join(map(str, r['material']))} | {r['capture']} | {fmt(r['radial'])} | "
              f"{fmt(r['residual'])} | {fmt(r['structured'])} | {fmt(r['shared'])} | "
              f"{r['uniform']} | {fmt(e.get('d'))} | {fmt(e.get('r'))} | "
              f"{fmt(e.get('s'))} | {fmt(e.get('height'))} | {r['seconds']:.2f} |")
    for kind in ("ideal", "handheld"):
        sel = [r for r in rows if r["capture"].startswith(kind)]
        print(f"{kind}: {sum(r['uniform'] for r in sel)} of {len(sel)} taken as uniform")
    if args.png:
        write_png(args.png, picture(min(args.draws, 1), 2, 2.414, 10.0), bits=8)
        print(f"\npicture: {args.png}")
    if args.json:
        with atomic_write(args.json) as tmp:
            tmp.write_text(json.dumps({"max_radial": MAX_RADIAL, "max_residual": MAX_RESIDUAL,
                                       "max_shared": MAX_SHARED,
                                       "textured": sets, "constants": rows}, indent=1))


if __name__ == "__main__":
    exit_on_error("uniform_gate", main)
