"""The authors' released ``TwoBranchNet`` with their input features (CONVENTIONS section 4),
so ``net_g_syn.pth`` (``variant=syn``) and ``net_g_real.pth`` (``variant=real``) load with
strict key matching. Use it with ``relation=reference``; the sizes are ``model=paper``."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import Tensor

from nfp.errors import ConfigError
from nfp.learn.features import relation_channels, to_signed, with_log
from nfp.learn.nets.interfaces import Predictor, PredictorInputs
from nfp.learn.nets.nafnet import TwoBranchNet
from nfp.registry import register

ALBEDO_CHANNELS = {"syn": 18, "real": 30}
MASK_THRESHOLD = 0.95


@register("predictor", "nfplight_reference")
class NFPLightReference(Predictor):
    """Args: ``variant`` ``syn`` (A = [I_N, I_F, clip(K_L I_F)]) or ``real``
    (A = [raw I_N, raw I_F, I_N, I_F, clip(K_L I_F)], mask also flags raw saturation)."""

    def __init__(
        self,
        variant: str = "syn",
        sizes: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        if variant not in ALBEDO_CHANNELS:
            raise ConfigError(f"predictor.variant must be syn or real, got '{variant}'")
        self.variant = variant
        self.net = TwoBranchNet(ALBEDO_CHANNELS[variant], 3, sizes)

    @staticmethod
    def config_from_weights(state: Mapping[str, Tensor]) -> list[str]:
        """Config overrides that fit a released state dict: the variant, read from the
        albedo branch's input channels (18: ``syn``, 30: ``real``)."""
        weight = state.get("intro_albedo.weight")
        by_channels = {c: v for v, c in ALBEDO_CHANNELS.items()}
        variant = by_channels.get(int(weight.shape[1])) if weight is not None else None
        return [f"predictor.variant={variant}"] if variant else []

    def features(self, x: PredictorInputs) -> Tensor:
        """The release's network input, ``(B, 21 | 33, H, W)`` in [-1, 1]."""
        gained = (x.relation.k_l.view(-1, 1, 1, 1) * x.far).clamp(0, 1)
        if self.variant == "syn":
            images = [x.near, x.far, gained]
            rel = relation_channels(x.relation, normalised=True)
        else:
            images = [x.raw_near, x.raw_far, x.near, x.far, gained]
            raw_sat = ((x.raw_near.amax(1, keepdim=True) > MASK_THRESHOLD)
                       | (x.raw_far.amax(1, keepdim=True) > MASK_THRESHOLD))
            rel = relation_channels(x.relation, normalised=True)
            rel = torch.cat([rel[:, :2], rel[:, 2:] * (~raw_sat).to(rel.dtype)], dim=1)
        return to_signed(torch.cat([with_log(images), rel], dim=1))

    def forward(self, inputs: PredictorInputs) -> Tensor:
        return self.net(self.features(inputs))
