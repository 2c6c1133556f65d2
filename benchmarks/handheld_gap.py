"""Where does a model's hand-held gap come from? Each part of the capture noise alone.

Issue 12 asks for hand-held figures within 15 % of the ideal ones. The hand-held inputs
(CONVENTIONS section 5) carry three things at once: image noise, sideways offsets of the
flash/camera (x, y) and height offsets (z). This scores a model on the same materials with
each part alone, through ``task=eval``'s loop and metrics, and prints every figure's ratio
to its ideal one:

- ``ideal``: no offsets, no noise;
- ``noise``: the image noise alone (``noise.position_scale=0``);
- ``xy``: the sideways offsets alone (``noise.z_std=0 noise.snr_scale=0``);
- ``z``: the height offsets alone (``noise.xy_std=0 noise.snr_scale=0``);
- ``offsets``: both offsets, no image noise (``noise.snr_scale=0``);
- ``handheld``: everything, the hand-held inputs of ``task=eval``;
- ``far_height``: the hand-held inputs, and the model is told the height each far shot
  was taken from (an oracle: a capture that measured it). :func:`nfp.learn.inference.estimate`
  brings such a far photo to the brightness it would have at the model's far height.
  ``--far-error SIGMA`` makes it a measurement: the height told is the true one times
  ``exp(SIGMA e)``, e ~ N(0, 1) seeded per material (how well must a capture measure it?).

The noise model scales one set of draws per material, so every row sees the same offsets
and noise, each part at its full size or at 0.

    python benchmarks/handheld_gap.py [--checkpoint default] [--split val|test] [--count 24]
        [--factors ideal z handheld] [--far-error 0.02] [--threads 1] [--json OUT.json]
        [--set data=deschaintre_split --set data.root=DIR]
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

import torch

from nfp.app.loading import load_model, subset_config
from nfp.errors import NfpError, exit_on_error
from nfp.evaluation.protocol import ModelMethod, Scene
from nfp.evaluation.selection import FIGURES, ratio_cells
from nfp.evaluation.selection import HANDHELD_CRITERION as CRITERION
from nfp.evaluation.testset import evaluate
from nfp.io import atomic_write
from nfp.learn.model import MaterialModel


class KnownFarHeight(ModelMethod):
    """The model told the height of the scene's far shot: its true position times
    ``exp(error e)``, e ~ N(0, 1) drawn from ``(seed, scene.index)`` (0: exact)."""

    def __init__(self, model: MaterialModel, error: float = 0.0, seed: int = 0) -> None:
        super().__init__(model)
        if error < 0:
            raise NfpError(f"the far height's error must be >= 0, got {error}")
        self.error, self.seed = error, seed

    def distances(self, scene: Scene) -> tuple[float, float]:
        if scene.positions is None:
            raise NfpError("far_height needs the shots' positions (synthetic scenes only)")
        draw = torch.randn((), generator=torch.Generator().manual_seed(self.seed * 1_000_003
                                                                       + scene.index))
        return scene.h_near, float(scene.positions[1, 2]) * math.exp(self.error * float(draw))


# factor -> (eval.inputs, noise overrides, method): each part of the hand-held noise alone
FACTORS: dict[str, tuple[str, tuple[str, ...], type[ModelMethod]]] = {
    "ideal": ("ideal", (), ModelMethod),
    "noise": ("handheld", ("noise.position_scale=0",), ModelMethod),
    "xy": ("handheld", ("noise.z_std=0", "noise.snr_scale=0"), ModelMethod),
    "z": ("handheld", ("noise.xy_std=0", "noise.snr_scale=0"), ModelMethod),
    "offsets": ("handheld", ("noise.snr_scale=0",), ModelMethod),
    "handheld": ("handheld", (), ModelMethod),
    "far_height": ("handheld", (), KnownFarHeight),
}


def gap(checkpoint: str, factors: list[str], split: str, count: int,
        overrides: list[str], far_error: float = 0.0) -> dict[str, dict[str, float]]:
    """Mean figures (:data:`FIGURES`) of ``checkpoint`` per factor, on the first ``count``
    materials of ``split``, and the number of materials they are over (``count``: a
    material that fails is left out, as in ``task=eval``); ``far_error``: the
    ``far_height`` factor's (:class:`KnownFarHeight`).

    Raises:
        NfpError: every material of a factor failed.
    """
    model = load_model(checkpoint)
    scores = {}
    for name in factors:
        inputs, noise, method = FACTORS[name]
        cfg = subset_config(split, count, inputs, [*overrides, *noise])
        scorer = KnownFarHeight(model, far_error) if method is KnownFarHeight else method(model)
        record, _ = evaluate(scorer, f"{checkpoint} {name}", cfg, split=split)
        for f in record["failures"]:  # logged by evaluate; the means leave it out
            print(f"handheld_gap: {name}: material {f['index']} failed: {f['error']}")
        if not record["count"]:
            raise NfpError(f"{name}: every material failed ({record['failures'][0]['error']})")
        scores[name] = {**{k: float(record["mean"][k]) for k in FIGURES},
                        "count": record["count"]}
    return scores


def table(scores: dict[str, dict[str, float]]) -> str:
    """Markdown: each factor's figures and, where ``ideal`` was scored, ratios to it (a
    ratio over :data:`CRITERION` in bold)."""
    ideal = scores.get("ideal")
    lines = ["| inputs | " + " | ".join(FIGURES) + " |", "|---" * (len(FIGURES) + 1) + "|"]
    for name, row in scores.items():
        cells = ratio_cells(row, None if name == "ideal" else ideal)
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", default="default",
                    help="a bundle name or folder (a training checkpoint: write its bundle "
                         "with validate_checkpoints.py --export first)")
    ap.add_argument("--split", choices=("test", "val"), default="val")
    ap.add_argument("--count", type=int, default=24, help="materials (the first COUNT)")
    ap.add_argument("--factors", nargs="+", choices=tuple(FACTORS), default=list(FACTORS))
    ap.add_argument("--far-error", type=float, default=0.0, metavar="SIGMA",
                    help="far_height: the told height's log-normal error (0.02: 2 %%)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override (repeatable), e.g. the test set's data")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--json", help="write the scores here")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    scores = gap(args.checkpoint, args.factors, args.split, args.count, args.set,
                 args.far_error)
    print(f"{args.checkpoint} on the first {args.count} {args.split} materials "
          f"({' '.join(args.set) or 'the configured sets'}); ratios to ideal in brackets, "
          f"over {CRITERION} in bold"
          + (f"; far_height told with a {args.far_error:g} log-normal error" if args.far_error
             else "") + "\n")
    print(table(scores))
    if args.json:
        record: dict[str, Any] = {"checkpoint": args.checkpoint, "split": args.split,
                                  "count": args.count, "overrides": args.set,
                                  "far_error": args.far_error,
                                  "scores": scores}
        with atomic_write(args.json) as tmp:
            tmp.write_text(json.dumps(record, indent=1))


if __name__ == "__main__":
    exit_on_error("handheld_gap", main)
