"""What denoiser and predictor plugins look like to the rest of nfp."""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor, nn

from nfp.relation import RelationResult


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
