"""What denoiser and predictor plugins look like to the rest of nfp."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from torch import Tensor, nn

from nfp.learn.features import predictor_channels
from nfp.physics.relation import RelationResult


@dataclass
class PredictorInputs:
    """Everything a predictor may use, all ``(B, C, H, W)``.

    Attributes:
        near, far: the (denoised) clipped linear captures.
        raw_near, raw_far: the registered captures before denoising (equal to ``near``
            and ``far`` when there is no denoiser, and in stage-1 training).
        relation: the relation extractor's result on ``near``/``far``.
    """

    near: Tensor
    far: Tensor
    raw_near: Tensor
    raw_far: Tensor
    relation: RelationResult


class Denoiser(nn.Module):
    """``forward(near, far) -> (near, far)``: clipped linear ``(B, 3, H, W)`` in and out."""

    def forward(self, near: Tensor, far: Tensor) -> tuple[Tensor, Tensor]:
        raise NotImplementedError


class Predictor(nn.Module):
    """``forward(PredictorInputs) -> (B, 10, H, W)`` SVBRDF in network space [-1, 1]."""

    def forward(self, inputs: PredictorInputs) -> Tensor:
        raise NotImplementedError


class FeaturePredictor(Predictor):
    """A predictor fed :func:`nfp.learn.features.predictor_channels` (30 image + 3 relation
    channels); subclasses choose the network.

    Args:
        sizes: U-Net sizes (``model=small|paper``).
        normalised_relation: the relation plugin already outputs maps in [0, 1]
            (``reference``).
    """

    def __init__(self, sizes: Mapping[str, Any] | None = None,
                 normalised_relation: bool = False) -> None:
        super().__init__()
        self.net = self.make_net(sizes)
        self.normalised_relation = normalised_relation

    def make_net(self, sizes: Mapping[str, Any] | None) -> nn.Module:
        raise NotImplementedError

    def forward(self, inputs: PredictorInputs) -> Tensor:
        return self.net(predictor_channels(inputs, self.normalised_relation))
