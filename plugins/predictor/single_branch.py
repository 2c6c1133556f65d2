"""Single-branch predictor (the paper's "w/o TBNet"): one NAFNet U-Net sees every feature
of the two-branch model (33 channels) and outputs all four maps."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from torch import nn

from nfp.learn.nets.interfaces import FeaturePredictor
from nfp.learn.nets.nafnet import NAFUNet
from nfp.registry import register

IN_CHANNELS = 33


@register("predictor", "single_branch")
class SingleBranchPredictor(FeaturePredictor):
    def make_net(self, sizes: Mapping[str, Any] | None) -> nn.Module:
        return NAFUNet(IN_CHANNELS, 10, sizes, activation="tanh")
