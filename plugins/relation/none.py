"""No relation map (the paper's "w/o RE" ablation): R_M and its log are zeros.

K_L, K_theta and the over-exposure mask are still computed, so predictors that use
the gained far image keep working.
"""

from __future__ import annotations

import torch
from torch import Tensor

from nfp.physics.relation import RelationExtractor
from nfp.registry import register


@register("relation", "none")
class NoRelation(RelationExtractor):
    """Zero relation map."""

    def relation_map(
        self, near: Tensor, far: Tensor, gain: Tensor, cos_n: Tensor, cos_f: Tensor,
        cos_gap: Tensor,
    ) -> tuple[Tensor, Tensor]:
        zero = torch.zeros_like(near[:, :1])
        return zero, zero.clone()
