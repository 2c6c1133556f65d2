"""Per-pixel inverse rendering: Adam on the four maps to reproduce the input photos.

Maps live in an unconstrained space that keeps them valid (:func:`nfp.refine.to_params`:
normal = normalize(u, v, 1) from two free slopes, d, r, s = sigmoid(logits)). The loss is
L1 between log(x + 0.01) of the clipped renders and of the inputs, plus ``smoothness`` x the
total variation of the maps and ``normal_prior`` times the mean squared slope (with two
co-located shots, tilting the normals explains shading as well as the albedo does; the
prior prefers flat). Inputs: the near/far pair (``inputs=near_far``) or ``n``
near-field shots with the co-located flash/camera at random positions on the cap of
polar angle up to 30 deg at distance h_N (``inputs=near_n``, the paper's "challenging
comparison"). Start: constant maps, or a bundle's prediction (``init=BUNDLE``, the way
DIR and MaterialGAN start from a feed-forward estimate).
"""

from __future__ import annotations

import torch
from torch import Tensor

from nfp.errors import check_choice
from nfp.evaluation.protocol import Scene
from nfp.learn.refinement import from_params, to_params
from nfp.physics.render import colocated, hemisphere_positions
from nfp.physics.svbrdf import SVBRDF
from nfp.registry import register

INPUTS = ("near_far", "near_n")


def total_variation(t: Tensor) -> Tensor:
    return (t[..., 1:, :] - t[..., :-1, :]).abs().mean() + (t[..., 1:] - t[..., :-1]).abs().mean()


@register("baseline", "optim")
class OptimBaseline:
    def __init__(self, inputs: str = "near_far", n: int = 20, iterations: int = 300,
                 lr: float = 0.02, smoothness: float = 0.1, normal_prior: float = 0.1,
                 init: str | None = None, seed: int = 0) -> None:
        check_choice("baseline.inputs", inputs, INPUTS)
        self.inputs, self.n, self.iterations = inputs, n, iterations
        self.lr, self.smoothness, self.normal_prior, self.seed = lr, smoothness, normal_prior, seed
        self.init_model = None
        if init:
            from nfp.app.loading import load_model

            self.init_model = load_model(init)

    def targets(self, scene: Scene) -> tuple[Tensor, Tensor]:
        """Input images ``(k, 3, H, W)`` and their flash positions ``(k, 3)``."""
        if self.inputs == "near_far":
            pos = torch.tensor([[0.0, 0.0, scene.h_near], [0.0, 0.0, scene.h_far]])
            return torch.cat([scene.near, scene.far]), pos
        gen = torch.Generator().manual_seed(self.seed * 1_000_003 + scene.index)
        pos = hemisphere_positions(self.n, scene.h_near, 30.0, gen)
        return scene.shots(pos), pos

    def start(self, scene: Scene) -> SVBRDF:
        if self.init_model is not None:
            return self.init_model.predict(scene.near, scene.far).to("cpu")
        return SVBRDF.constant(0.5, 0.5, 0.04, scene.near.shape[-1])

    def __call__(self, scene: Scene) -> SVBRDF:
        images, pos = self.targets(scene)
        m0 = self.start(scene)
        u = to_params(m0, eps=1e-3).requires_grad_(True)  # slopes (2) and logits (7)
        opt = torch.optim.Adam([u], lr=self.lr)
        for _ in range(self.iterations):
            m = from_params(u)
            loss = (self.fit_error(m, images, pos, scene.lamp_intensity)
                    + self.smoothness * sum(total_variation(t) for t in (m.n, m.d, m.r, m.s))
                    + self.normal_prior * u[:, :2].pow(2).mean())
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            return from_params(u)

    @staticmethod
    def fit_error(m: SVBRDF, images: Tensor, pos: Tensor, lamp_intensity: float) -> Tensor:
        """Mean L1 of log(x + 0.01) between renders of ``m`` and the input ``images``."""
        many = SVBRDF(*(t.expand(len(images), -1, -1, -1) for t in (m.n, m.d, m.r, m.s)))
        img = colocated(many, pos, lamp_intensity).clamp(0, 1)
        return (torch.log(img + 0.01) - torch.log(images + 0.01)).abs().mean()
