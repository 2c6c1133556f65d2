"""``refiner=chain``: refiners one after the other, each starting from the previous one's
maps (e.g. ``network`` then ``maps``: the adapted network's estimate is then fitted map by
map, with the prior anchored at it)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

from torch import Tensor

from nfp.app.loading import configured
from nfp.errors import ConfigError
from nfp.learn.inference import Estimate
from nfp.learn.model import MaterialModel
from nfp.learn.refinement import CaptureFacts, Clock, Refinement, Refiner, build
from nfp.registry import register


@register("refiner", "chain")
class ChainRefiner(Refiner):
    """Args: ``steps``, refiner configs run in order: ``{name: ..., <parameters>}`` over
    ``conf/refiner/NAME.yaml``. A step starts from the previous one's maps and position
    offsets."""

    name = "chain"

    def __init__(self, steps: Sequence[Mapping[str, Any]]) -> None:
        super().__init__()
        if not steps:
            raise ConfigError("refiner.steps must list at least one refiner config")
        if any(dict(s).get("name") == "chain" for s in steps):
            raise ConfigError("refiner.steps cannot hold another chain")
        self.steps = [build(configured(**dict(s))) for s in steps]

    def __call__(self, model: MaterialModel, near: Tensor, far: Tensor, facts: CaptureFacts,
                 est: Estimate) -> Refinement:
        clock = Clock(float("inf"))
        reports = []
        for step in self.steps:
            out = step(model, near, far, facts, est)
            est, facts = replace(est, svbrdf=out.svbrdf), replace(facts, moved=out.moved)
            reports.append(out.report)
        return Refinement(est.svbrdf, {
            "refiner": self.name, "data_before": reports[0].get("data_before"),
            "data_after": reports[-1].get("data_after"),
            "iterations": sum(r.get("iterations", 0) for r in reports),
            "time_s": clock.elapsed, "steps": reports}, facts.moved)
