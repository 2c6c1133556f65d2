"""``refiner=none``: the network's estimate as it is (the default)."""

from __future__ import annotations

from torch import Tensor

from nfp.learn.inference import Estimate
from nfp.learn.model import MaterialModel
from nfp.learn.refinement import CaptureFacts, Refinement, Refiner
from nfp.registry import register


@register("refiner", "none")
class NoRefiner(Refiner):
    name = "none"

    def __init__(self) -> None:
        super().__init__()

    def __call__(self, model: MaterialModel, near: Tensor, far: Tensor, facts: CaptureFacts,
                 est: Estimate) -> Refinement:
        return Refinement(est.svbrdf, {"refiner": "none"})
