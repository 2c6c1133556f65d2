"""``refiner=network``: test-time adaptation of the predictor to this one capture.

A deep copy of the model (the caller's is never touched) takes ``iterations`` Adam steps
on its predictor's weights (``layers=all``) or on its decoder's only (``layers=decoder``:
everything but the encoders), from the loaded weights, with the same loss as
``refiner=maps``: the capture-model data term of its maps plus the per-map prior to the
original estimate (:mod:`nfp.refine`). Captures up to ``max_size`` px adapt on the whole
image; larger ones on a random ``max_size`` window per step, rendered with the geometry
of its place on the sample. The adapted copy then runs :func:`nfp.learn.inference.estimate`
(tiled like the original) for the returned maps.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence

import torch
from torch import Tensor, nn
from tqdm import tqdm

from nfp.errors import ConfigError, check_choice
from nfp.learn.inference import Estimate, estimate
from nfp.learn.model import MaterialModel
from nfp.learn.refinement import (
    CaptureFacts,
    Clock,
    Refinement,
    Refiner,
    data_term,
    level_targets,
    measured_data,
    non_negative_int,
    positive_float,
    prior_term,
)
from nfp.physics.svbrdf import SVBRDF
from nfp.registry import register

LAYERS = ("all", "decoder")
# Parameter-name parts of the encoder side of our U-Nets (NAFUNet, TwoBranchNet).
ENCODER_PARTS = ("intro", "encoders", "downs", "middle_blks")


def trainable(predictor: nn.Module, layers: str) -> list[nn.Parameter]:
    """The predictor parameters that ``layers`` adapts."""
    named = list(predictor.named_parameters())
    if layers == "decoder":
        named = [(n, p) for n, p in named if not any(part in n for part in ENCODER_PARTS)]
    if not named:
        raise ConfigError(f"refiner.layers={layers}: the predictor has no such parameters")
    return [p for _, p in named]


@register("refiner", "network")
class NetworkRefiner(Refiner):
    """Args: ``iterations`` (Adam steps), ``lr``, ``layers`` (all | decoder), ``tile`` and
    ``overlap`` of the final estimate, ``seed`` of the windows; the rest: :class:`Refiner`."""

    name = "network"

    def __init__(self, iterations: int = 20, lr: float = 1e-4, layers: str = "all",
                 time_s: float = 20.0, prior: Mapping[str, float] | None = None,
                 target: str = "raw", saturation: float = 0.95, max_size: int = 288,
                 tile: int = 288, overlap: int = 32, seed: int = 0,
                 positions: str = "free", position_sigma: Sequence[float] = (0.2, 0.2, 1.0),
                 position_prior: float = 0.0) -> None:
        super().__init__(time_s, prior, target, saturation, max_size, positions,
                         position_sigma, position_prior)
        check_choice("refiner.layers", layers, LAYERS)
        self.iterations = non_negative_int("iterations", iterations)
        self.lr, self.layers = positive_float("lr", lr), layers
        self.tile, self.overlap, self.seed = int(tile), int(overlap), int(seed)

    def __call__(self, model: MaterialModel, near: Tensor, far: Tensor, facts: CaptureFacts,
                 est: Estimate) -> Refinement:
        clock = Clock(self.time_s)
        net = copy.deepcopy(model).eval()  # eval: the loaded network's behaviour, no dropout
        net.requires_grad_(False)
        params = trainable(net.predictor, self.layers)
        for p in params:
            p.requires_grad_(True)
        moved = self.offsets(facts)
        opt = torch.optim.Adam([{"params": params}, *self.position_groups(moved)], lr=self.lr)
        full = self.targets(model, near, far, facts, est)
        x0 = est.svbrdf.to_network()
        far_gain = facts.exposure_ratio / model.exposure_ratio
        inputs = near.clamp(0, 1), (far * far_gain).clamp(0, 1)
        _, _, height, width = near.shape
        win = min(self.max_size, height, width)
        gen = torch.Generator().manual_seed(self.seed)
        done, stopped = 0, "iterations"
        for _ in tqdm(range(self.iterations), desc="refine network", unit="it", leave=False,
                      disable=None):
            if clock.over():
                stopped = "time"
                break
            top, left = (int(torch.randint(0, n - win + 1, (1,), generator=gen))
                         for n in (height, width))
            rows, cols = slice(top, top + win), slice(left, left + win)
            crop = torch.tensor([[top, left, height, width]])
            out = net(*(t[..., rows, cols] for t in inputs), crop=crop).svbrdf
            tgt = full if win == height == width else full.window(rows, cols)
            m = SVBRDF.from_network(out)  # unit normals, as the estimate's
            loss = (data_term(m, tgt, moved)
                    + prior_term(m.to_network(), x0[..., rows, cols], self.prior)
                    + self.position_term(moved))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            done += 1
        net.requires_grad_(False)
        refined = (estimate(net, near, far, facts.h_near, facts.h_far, facts.exposure_ratio,
                            self.tile, self.overlap, est.symmetries, est.fill).svbrdf
                   if done else est.svbrdf)
        tgt = level_targets(full, est.svbrdf, self.report_size(height))
        return self.finished(refined, {
            "refiner": self.name, "layers": self.layers,
            "data_before": measured_data(est.svbrdf, tgt, facts.moved),
            "data_after": measured_data(refined, tgt, moved), "data_px": tgt.size,
            "iterations": done, "stopped": stopped, "time_s": clock.elapsed}, moved)
