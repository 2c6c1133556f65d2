"""Single-branch predictor (the paper's "w/o TBNet"): one NAFNet U-Net sees every feature
of the two-branch model (33 channels) and outputs all four maps."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from torch import Tensor

from nfp.features import predictor_channels
from nfp.nets.interfaces import Predictor, PredictorInputs
from nfp.nets.nafnet import NAFUNet
from nfp.registry import register

IN_CHANNELS = 33


@register("predictor", "single_branch")
class SingleBranchPredictor(Predictor):
    def __init__(
        self,
        sizes: Mapping[str, Any] | None = None,
        normalised_relation: bool = False,
    ) -> None:
        super().__init__()
        self.net = NAFUNet(IN_CHANNELS, 10, sizes, activation="tanh")
        self.normalised_relation = normalised_relation

    def forward(self, inputs: PredictorInputs) -> Tensor:
        return self.net(predictor_channels(inputs, self.normalised_relation))
