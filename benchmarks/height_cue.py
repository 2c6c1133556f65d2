"""Does a hand-held pair tell the shots' heights? The relation's K_L against the truth.

For each material of the test (or validation) set, with hand-held inputs, it prints:
- the near and far shots' heights z_N and z_F, as the noise model drew them;
- K_L as the config's relation measures it from the 8-bit pair (the shipped ``exact``,
  ``kl: auto``: the ratio of the central ``relation.window`` pixels' means, or the nominal
  (h_F/h_N)^2 where that window clips);
- (z_F/z_N)^2, the centre pixel's ratio for offsets along z only (add
  ``--set noise.xy_std=0``); a window's ratio is lower under a sharp highlight, which
  falls off faster around the centre in the near shot than in the far one;
- the near height the relation's geometry uses (``--set relation.heights=kl``: the one
  K_L implies with h_F as configured; h_N otherwise) against z_N.

    python benchmarks/height_cue.py --set data=deschaintre_split \\
        --set data.root=../shared/data/deschaintre2018 --set noise.xy_std=0 \\
        [--set noise.snr_scale=0] [--split val] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import torch

from nfp import plugins, registry
from nfp.app.loading import compose_config
from nfp.errors import exit_on_error
from nfp.io import atomic_write
from nfp.learn.data import dataset
from nfp.physics.noise import Capture


class Recording:
    """A noise model that keeps the last capture it made (its drawn positions)."""

    def __init__(self, noise: Any) -> None:
        self.noise = noise
        self.last: Capture | None = None

    def __call__(self, *args: Any, **kwargs: Any) -> Capture:
        self.last = self.noise(*args, **kwargs)
        return self.last


def height_rows(overrides: list[str], split: str, count: int | None) -> list[dict[str, Any]]:
    """One row per material: index, material, z_N, z_F, K_L, measured, true_ratio, h_N
    (the relation's near height)."""
    cfg = compose_config(["task=eval", *overrides])
    plugins.discover()
    relation = registry.build("relation", cfg.relation)
    ds = dataset(cfg, split, int(cfg.eval.resolution), count)
    ds.noise = recording = Recording(ds.noise)
    h_n, h_f = float(cfg.capture.near), float(cfg.capture.far)
    nominal = (h_f / h_n) ** 2
    rows = []
    for i in range(len(ds)):
        sample = ds[i]
        cap = recording.last
        z_n, z_f = float(cap.near_position[0, 2]), float(cap.far_position[0, 2])
        # crop: a validation sample may be a window of a larger one, whose centre K_L reads
        k_l = relation.measure_kl(sample["noisy_near"][None], sample["noisy_far"][None],
                                  h_n, h_f, crop=sample["crop"][None])
        value = float(k_l[0])
        rows.append({"index": i, "material": ds.describe(i), "z_N": z_n, "z_F": z_f,
                     "K_L": value, "measured": abs(value - nominal) > 1e-6 * nominal,
                     "true_ratio": (z_f / z_n) ** 2,
                     "h_N": float(relation.near_height(k_l, h_n, h_f)[0])})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override (repeatable)")
    ap.add_argument("--split", choices=("test", "val"), default="test")
    ap.add_argument("--count", type=int, help="materials (default: the whole set)")
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args()
    torch.set_num_threads(1)
    rows = height_rows(args.set, args.split, args.count)
    print("| index | material | z_N | z_F | K_L | (z_F/z_N)^2 | K_L error | h_N | h_N error |\n"
          + "|---" * 9 + "|")
    for r in rows:
        err = f"{r['K_L'] / r['true_ratio'] - 1:+.1%}" if r["measured"] else "nominal"
        print(f"| {r['index']} | {r['material']} | {r['z_N']:.3f} | {r['z_F']:.3f} | "
              f"{r['K_L']:.2f} | {r['true_ratio']:.2f} | {err} | {r['h_N']:.3f} | "
              f"{r['h_N'] / r['z_N'] - 1:+.1%} |")
    errors = sorted(abs(r["K_L"] / r["true_ratio"] - 1) for r in rows if r["measured"])
    median = f"{errors[len(errors) // 2]:.1%}" if errors else "n/a"
    print(f"\nK_L measured on {len(errors)} of {len(rows)} pairs (median error {median}); "
          "the others clip at the centre and get the nominal (h_F/h_N)^2")
    h_errors = sorted(abs(r["h_N"] / r["z_N"] - 1) for r in rows)
    print(f"near height used against z_N: median error {h_errors[len(h_errors) // 2]:.1%} "
          f"over all {len(rows)} pairs")
    if args.json:
        with atomic_write(args.json) as tmp:
            tmp.write_text(json.dumps({"overrides": args.set, "split": args.split,
                                       "rows": rows}, indent=1))


if __name__ == "__main__":
    exit_on_error("height_cue", main)
