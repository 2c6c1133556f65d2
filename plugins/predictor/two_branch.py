"""Our two-branch predictor (Sec. 3.2.2).

Encoder 1 takes I_N, I_F, K I_F and the non-denoised registered images (placeholders
equal to I_N, I_F in stage 1), with their log-flattened copies (30 channels); decoder 1
gives d and s. Encoder 2 takes the relation map, its log and the trusted-pixel mask
(3 channels); decoder 2 starts from both bottlenecks and gives n and r
(features: :func:`nfp.features.predictor_channels`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from torch import Tensor

from nfp.features import predictor_channels
from nfp.nets.interfaces import Predictor, PredictorInputs
from nfp.nets.nafnet import TwoBranchNet
from nfp.registry import register

IMAGE_CHANNELS = 30  # 5 RGB images and their log-flattened copies
RELATION_CHANNELS = 3


@register("predictor", "two_branch")
class TwoBranchPredictor(Predictor):
    """Args: U-Net sizes of both branches; ``normalised_relation`` when the relation
    plugin already outputs maps in [0, 1] (``reference``)."""

    def __init__(
        self,
        sizes: Mapping[str, Any] | None = None,
        normalised_relation: bool = False,
    ) -> None:
        super().__init__()
        self.net = TwoBranchNet(IMAGE_CHANNELS, RELATION_CHANNELS, sizes)
        self.normalised_relation = normalised_relation

    def forward(self, inputs: PredictorInputs) -> Tensor:
        return self.net(predictor_channels(inputs, self.normalised_relation))
