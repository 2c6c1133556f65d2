"""Are the normals too flat? A model's normal error split into broad and fine relief.

For each material of a Deschaintre-format folder part (centre 256-px crops, the ideal
near/far pair of CONVENTIONS §6) or of the procedural validation set, the normals' x, y
(true and estimated) are split by a Gaussian blur of ``--sigma`` px into a broad band (the
blur) and a fine band (the rest). Per band it reports the true relief (RMS about the
mean), the error (RMS) and the least-squares gain ``<est, true> / <est, est>``: 1 when the
estimate has the right amplitude, above 1 when it is too flat (its bumps too weak) and
below 1 when it invents relief.

    python benchmarks/normal_bands.py --part test [--checkpoint default] [--json OUT.json]
    python benchmarks/normal_bands.py --part val_procedural --count 24
"""

from __future__ import annotations

import argparse
import json

import torch
from kornia.filters import gaussian_blur2d
from torch import Tensor

from nfp.app.loading import compose_config, load_model
from nfp.errors import exit_on_error
from nfp.io import atomic_write
from nfp.learn.data import FOLDER_PARTS, dataset
from nfp.learn.inference import estimate
from nfp.physics.svbrdf import SVBRDF

COLUMNS = ("error", "broad_error", "fine_error", "broad_relief", "fine_relief",
           "broad_gain", "fine_gain")


def bands(n: Tensor, sigma: float) -> tuple[Tensor, Tensor]:
    """Normals' x, y ``(B, 2, H, W)`` as ``(broad about its mean, fine)``."""
    broad = gaussian_blur2d(n, (int(6 * sigma) | 1,) * 2, (sigma, sigma), border_type="reflect")
    return broad - broad.mean((2, 3), keepdim=True), n - broad


def rms(t: Tensor) -> float:
    return float(t.pow(2).mean().sqrt())


def gain(est: Tensor, true: Tensor) -> float:
    return float((est * true).sum() / (est * est).sum().clamp_min(1e-12))


def measure(true: Tensor, est: Tensor, sigma: float) -> dict[str, float]:
    """The :data:`COLUMNS` of one material, normals ``(1, 3, H, W)``."""
    (tb, tf), (eb, ef) = bands(true[:, :2], sigma), bands(est[:, :2], sigma)
    return {"error": rms(est[:, :2] - true[:, :2]), "broad_error": rms(eb - tb),
            "fine_error": rms(ef - tf), "broad_relief": rms(tb), "fine_relief": rms(tf),
            "broad_gain": gain(eb, tb), "fine_gain": gain(ef, tf)}


def materials(part: str, root: str, count: int | None):
    """``(name, sample)`` of the chosen set: a folder part's files or procedural validation."""
    if part == "val_procedural":
        cfg = compose_config(["task=eval"])
        ds = dataset(cfg, "val", 256, count or 24)
        return [(f"procedural {i}", ds[i]) for i in range(len(ds))]
    source = f"{{kind: folder, root: '{root}', part: {part}, test_every: 4, weight: 1.0}}"
    cfg = compose_config(["task=eval", "data=deschaintre_split", f"data.root={root}",
                          f"data.eval_sources=[{source}]"])
    ds = dataset(cfg, "test", 256, None)
    names = [ds.sources[0][0].describe(i) for i in range(len(ds))]
    return [(names[i], ds[i]) for i in range(min(len(ds), count or len(ds)))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", default="default", help="a bundle name or folder")
    ap.add_argument("--part", default="test", choices=[*FOLDER_PARTS, "val_procedural"])
    ap.add_argument("--data", default="../shared/data/deschaintre2018",
                    help="the Deschaintre-format folder")
    ap.add_argument("--count", type=int, help="the first N materials only")
    ap.add_argument("--sigma", type=float, default=4.0, help="the band split, px at 256 px")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", help="write the rows and the mean here")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = load_model(args.checkpoint)
    cfg = compose_config(["task=eval"])  # the test protocol's capture (CONVENTIONS §6)
    h_near, h_far = float(cfg.capture.near), float(cfg.capture.far)
    rows = {}
    print("| material | " + " | ".join(COLUMNS) + " |\n|---" * (len(COLUMNS) + 1) + "|")
    for name, sample in materials(args.part, args.data, args.count):
        true = SVBRDF.from_network(sample["maps"][None]).n
        est = estimate(model, sample["near"][None], sample["far"][None], h_near, h_far).svbrdf.n
        rows[name] = measure(true, est, args.sigma)
        print(f"| {name} | " + " | ".join(f"{rows[name][c]:.4f}" for c in COLUMNS) + " |",
              flush=True)
    mean = {c: sum(r[c] for r in rows.values()) / len(rows) for c in COLUMNS}
    print("| **mean** | " + " | ".join(f"{mean[c]:.4f}" for c in COLUMNS) + " |")
    if args.json:
        with atomic_write(args.json) as tmp:
            tmp.write_text(json.dumps({"checkpoint": args.checkpoint, "part": args.part,
                                       "sigma": args.sigma, "rows": rows, "mean": mean},
                                      indent=1))


if __name__ == "__main__":
    exit_on_error("normal_bands", main)
