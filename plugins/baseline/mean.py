"""The sanity floor: predict the mean maps of the training materials, whatever the input."""

from __future__ import annotations

from typing import Any

import torch

from nfp import registry
from nfp.evaluation.protocol import Scene
from nfp.physics.svbrdf import SVBRDF


@registry.register("baseline", "mean")
class MeanBaseline:
    """Args: ``samples`` training materials of the ``material`` source to average
    (the default training set: procedural, seed 0)."""

    def __init__(self, samples: int = 64, material: dict[str, Any] | None = None) -> None:
        self.samples = samples
        self.source = registry.build("material", material or {"name": "procedural", "seed": 0})
        self._cache: dict[int, SVBRDF] = {}

    def mean_maps(self, resolution: int) -> SVBRDF:
        if resolution not in self._cache:
            net = torch.stack([self.source(i, resolution).to_network()[0]
                               for i in range(self.samples)]).mean(0, keepdim=True)
            self._cache[resolution] = SVBRDF.from_network(net)
        return self._cache[resolution]

    def __call__(self, scene: Scene) -> SVBRDF:
        return self.mean_maps(scene.near.shape[-1])
