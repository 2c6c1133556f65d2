"""The relation map the authors' released weights were trained on.

Differences from Eq. 5, as in the release: the gained far image is clipped to [0, 1]
before the difference, whose absolute value is averaged over RGB (not taken of the
RGB means); the denominator is (cos_F - cos_N) / cos_N normalised by its maximum and
floored at 1e-5; the radius is measured in units of S/2 pixels from the image centre;
the map and its log (floored at 1e-5) are each min-max normalised per image and
inverted (1 - x).
"""

from __future__ import annotations

import torch
from torch import Tensor

from nfp.physics.relation import RelationExtractor
from nfp.registry import register

FLOOR = 1e-5


def _inverted_minmax(x: Tensor) -> Tensor:
    """1 - (x - min) / max(max - min, 1e-5), per image, ``(B, 1, H, W)``."""
    lo = x.amin((1, 2, 3), keepdim=True)
    hi = x.amax((1, 2, 3), keepdim=True)
    return 1 - (x - lo) / (hi - lo).clamp_min(FLOOR)


@register("relation", "reference")
class ReferenceRelation(RelationExtractor):
    """Released-code relation map (normalised and inverted, values in [0, 1])."""

    theta_power = 1
    grid = "reference"

    def relation_map(
        self, near: Tensor, far: Tensor, gain: Tensor, cos_n: Tensor, cos_f: Tensor,
        cos_gap: Tensor,
    ) -> tuple[Tensor, Tensor]:
        coeff = cos_gap / cos_n  # (cos_F - cos_N) / cos_N
        coeff = (coeff / coeff.amax()).clamp_min(FLOOR)
        diff = ((gain * far).clamp(0, 1) - near).abs().mean(1, keepdim=True)
        relation = diff / coeff
        log_relation = torch.log(relation.clamp_min(FLOOR))
        return _inverted_minmax(relation), _inverted_minmax(log_relation)

    def mask_gain(self, k_l: Tensor, gain: Tensor) -> Tensor:
        # The release flags the far image gained by K_L only (no K_theta).
        return k_l.view(-1, 1, 1, 1)
