"""Our two-branch predictor (Sec. 3.2.2).

Encoder 1 takes I_N, I_F, K I_F and the non-denoised registered images (placeholders
equal to I_N, I_F in stage 1), with their log-flattened copies (30 channels); decoder 1
gives d and s. Encoder 2 takes the relation map, its log and the trusted-pixel mask
(3 channels); decoder 2 starts from both bottlenecks and gives n and r
(features: :func:`nfp.learn.features.predictor_channels`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from torch import nn

from nfp.learn.nets.interfaces import FeaturePredictor
from nfp.learn.nets.nafnet import TwoBranchNet
from nfp.registry import register

IMAGE_CHANNELS = 30  # 5 RGB images and their log-flattened copies
RELATION_CHANNELS = 3


@register("predictor", "two_branch")
class TwoBranchPredictor(FeaturePredictor):
    def make_net(self, sizes: Mapping[str, Any] | None) -> nn.Module:
        return TwoBranchNet(IMAGE_CHANNELS, RELATION_CHANNELS, sizes)
