"""Single-image baseline (Deschaintre et al. 2018-like): one NAFNet U-Net sees only the
near-field flash photo and its log-flattened copy (6 channels). Trained with the same
pipeline (``task=train predictor=single_image``), evaluated as a checkpoint."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from torch import Tensor

from nfp.learn.features import to_signed, with_log
from nfp.learn.nets.interfaces import Predictor, PredictorInputs
from nfp.learn.nets.nafnet import NAFUNet
from nfp.registry import register


@register("predictor", "single_image")
class SingleImagePredictor(Predictor):
    def __init__(self, sizes: Mapping[str, Any] | None = None) -> None:
        super().__init__()
        self.net = NAFUNet(6, 10, sizes, activation="tanh")

    def forward(self, inputs: PredictorInputs) -> Tensor:
        return self.net(to_signed(with_log([inputs.near])))
