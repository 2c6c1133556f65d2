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

With ``--learn N`` it also trains a small network (:class:`HeightReadout`, a 32-px view
of the pair) for ``--steps`` steps on N hand-held training pairs to read both heights, and
prints its mean absolute error on the set's pairs against that of the nominal heights:
can a learner read a height from the photos where K_L does not?

    python benchmarks/height_cue.py --set data=deschaintre_split \\
        --set data.root=../shared/data/deschaintre2018 --set noise.xy_std=0 \\
        [--set noise.snr_scale=0] [--split val] [--learn 16000 --steps 3000] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import itertools
import json
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from tqdm import tqdm

from nfp import plugins, registry
from nfp.app.loading import compose_config
from nfp.errors import exit_on_error
from nfp.io import atomic_write
from nfp.learn.data import dataset
from nfp.physics.relation import log_flatten


def height_rows(overrides: list[str], split: str, count: int | None) -> list[dict[str, Any]]:
    """One row per material: index, material, z_N, z_F, K_L, measured, true_ratio, h_N
    (the relation's near height)."""
    cfg = compose_config(["task=eval", *overrides])
    plugins.discover()
    relation = registry.build("relation", cfg.relation)
    ds = dataset(cfg, split, int(cfg.eval.resolution), count)
    h_n, h_f = float(cfg.capture.near), float(cfg.capture.far)
    nominal = (h_f / h_n) ** 2
    rows = []
    for i in range(len(ds)):
        sample = ds[i]
        z_n, z_f = (float(z) for z in sample["noisy_positions"][:, 2])
        # crop: a validation sample may be a window of a larger one, whose centre K_L reads
        k_l = relation.measure_kl(sample["noisy_near"][None], sample["noisy_far"][None],
                                  h_n, h_f, crop=sample["crop"][None])
        value = float(k_l[0])
        rows.append({"index": i, "material": ds.describe(i), "z_N": z_n, "z_F": z_f,
                     "K_L": value, "measured": abs(value - nominal) > 1e-6 * nominal,
                     "true_ratio": (z_f / z_n) ** 2,
                     "h_N": float(relation.near_height(k_l, h_n, h_f)[0])})
    return rows


READOUT_PX = 32  # the falloff that tells a height is smooth: a 32-px view of the pair
# Typical sizes of the targets log(z_N / h_N) and log(z_F / h_F) (CONVENTIONS section 5):
# each is scaled by its own, so that both weigh alike in the loss.
READOUT_SCALE = (0.4, 0.1)


def readout_inputs(near: Tensor, far: Tensor) -> Tensor:
    """Clipped linear pairs ``(B, 3, H, W)`` each as :class:`HeightReadout` sees them:
    ``(B, 11, 32, 32)``: lf(near), lf(far), both clip masks, their log luminance ratio and
    the pixel coordinates, in about [-1, 1]."""
    near, far = (F.adaptive_avg_pool2d(t, READOUT_PX) for t in (near, far))
    ratio = (near.mean(1, keepdim=True) + 1e-3).log() - (far.mean(1, keepdim=True) + 1e-3).log()
    clip = [(t.amax(1, keepdim=True) > 0.98).to(t) for t in (near, far)]
    axis = torch.linspace(-1, 1, READOUT_PX, device=near.device)
    ys, xs = torch.meshgrid(-axis, axis, indexing="ij")
    xy = torch.stack([xs, ys])[None].expand(near.shape[0], -1, -1, -1)
    unit = torch.cat([log_flatten(near), log_flatten(far), *clip], 1) * 2 - 1
    return torch.cat([unit, ratio / 4, xy], 1)


class HeightReadout(nn.Module):
    """Three strided convolutions and a two-layer head: a pair ``(B, 3, H, W)`` each ->
    ``(B, 2)``, log(z_N / h_N) and log(z_F / h_F) over :data:`READOUT_SCALE`."""

    def __init__(self, width: int = 32) -> None:
        super().__init__()
        widths = [11, width, 2 * width, 4 * width]
        layers: list[nn.Module] = []
        for a, b in itertools.pairwise(widths):
            layers += [nn.Conv2d(a, b, 3, 2, 1), nn.GroupNorm(8, b), nn.SiLU()]
        side = READOUT_PX // 8
        self.body = nn.Sequential(*layers, nn.Flatten(), nn.Linear(4 * width * side**2, 128),
                                  nn.SiLU(), nn.Linear(128, 2))

    def forward(self, near: Tensor, far: Tensor) -> Tensor:
        return self.body(readout_inputs(near, far))


def readout_targets(positions: Tensor, h_n: float, h_f: float) -> Tensor:
    """``(B, 2, 3)`` shot positions -> ``(B, 2)`` scaled log heights (the network's targets)."""
    logs = torch.stack([(positions[:, 0, 2] / h_n).log(), (positions[:, 1, 2] / h_f).log()], 1)
    return logs / torch.tensor(READOUT_SCALE)


def pairs(ds: Any) -> tuple[Tensor, Tensor, Tensor]:
    """Every sample of ``ds``'s hand-held pair at :data:`READOUT_PX` px and its positions:
    ``(N, 3, 32, 32)`` twice and ``(N, 2, 3)``."""
    out: list[list[Tensor]] = [[], [], []]
    for i in tqdm(range(len(ds)), desc="height pairs", unit="pair"):
        s = ds[i]
        for part, t in zip(out, (s["noisy_near"], s["noisy_far"], s["noisy_positions"]),
                           strict=True):
            part.append(F.adaptive_avg_pool2d(t, READOUT_PX) if t.dim() == 3 else t)
    return torch.stack(out[0]), torch.stack(out[1]), torch.stack(out[2])


def learn_readout(overrides: list[str], count: int, steps: int, seed: int = 0
                  ) -> tuple[HeightReadout, float, float]:
    """A :class:`HeightReadout` trained on ``count`` hand-held pairs of the training set
    that ``overrides`` compose (``task=train``); with the config's ``h_N``, ``h_F``."""
    cfg = compose_config(["task=train", *overrides])
    near, far, pos = pairs(dataset(cfg, "train", int(cfg.data.sample_size or 256), count))
    h_n, h_f = float(cfg.capture.near), float(cfg.capture.far)
    torch.manual_seed(seed)
    net = HeightReadout()
    opt = torch.optim.AdamW(net.parameters(), 1e-3, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, 2e-3, total_steps=steps)
    gen = torch.Generator().manual_seed(seed)
    targets = readout_targets(pos, h_n, h_f)
    for _ in tqdm(range(steps), desc="height readout", unit="step"):
        i = torch.randint(0, len(pos), (64,), generator=gen)
        loss = F.smooth_l1_loss(net(near[i], far[i]), targets[i])
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    return net.eval(), h_n, h_f


@torch.no_grad()
def readout_errors(net: HeightReadout, ds: Any, h_n: float, h_f: float) -> dict[str, float]:
    """Mean absolute errors of ``net``'s z_N and z_F on ``ds``'s pairs, and of h_N, h_F."""
    near, far, pos = pairs(ds)
    logs = net(near, far) * torch.tensor(READOUT_SCALE)
    z = torch.stack([h_n * logs[:, 0].exp(), h_f * logs[:, 1].exp()], 1)
    true = pos[:, :, 2]
    nominal = torch.tensor([h_n, h_f])
    return {"z_N": float((z[:, 0] - true[:, 0]).abs().mean()),
            "z_F": float((z[:, 1] - true[:, 1]).abs().mean()),
            "nominal_z_N": float((nominal[0] - true[:, 0]).abs().mean()),
            "nominal_z_F": float((nominal[1] - true[:, 1]).abs().mean())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override (repeatable)")
    ap.add_argument("--split", choices=("test", "val"), default="test")
    ap.add_argument("--count", type=int, help="materials (default: the whole set)")
    ap.add_argument("--json", help="write the rows here")
    ap.add_argument("--learn", type=int, default=0, metavar="N",
                    help="also train a height readout on N hand-held training pairs")
    ap.add_argument("--steps", type=int, default=3000, help="the readout's training steps")
    ap.add_argument("--learn-set", action="append", metavar="KEY=VALUE",
                    help="the readout's training set (task=train overrides; default: "
                         "+experiment=extend_default data.curriculum=[])")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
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
    record: dict[str, Any] = {"overrides": args.set, "split": args.split, "rows": rows}
    if args.learn:
        learn_set = args.learn_set or ["+experiment=extend_default", "data.curriculum=[]"]
        net, h_n, h_f = learn_readout(learn_set, args.learn, args.steps)
        cfg = compose_config(["task=eval", *args.set])
        errors = readout_errors(net, dataset(cfg, args.split, int(cfg.eval.resolution),
                                             args.count), h_n, h_f)
        print(f"\nheight readout ({args.learn} pairs, {args.steps} steps), mean absolute "
              f"error over the {len(rows)} pairs: z_N {errors['z_N']:.3f} (nominal h_N "
              f"{errors['nominal_z_N']:.3f}), z_F {errors['z_F']:.3f} (nominal h_F "
              f"{errors['nominal_z_F']:.3f})")
        record["readout"] = {"pairs": args.learn, "steps": args.steps, "set": learn_set,
                             **errors}
    if args.json:
        with atomic_write(args.json) as tmp:
            tmp.write_text(json.dumps(record, indent=1))


if __name__ == "__main__":
    exit_on_error("height_cue", main)
