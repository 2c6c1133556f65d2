"""Eq. 5 of the paper as printed: R_M = |I_N - K_L K_theta I_F| / (cos_N |cos_N - cos_F|)."""

from __future__ import annotations

from nfp.physics.relation import RelationExtractor
from nfp.registry import register


@register("relation", "paper")
class PaperRelation(RelationExtractor):
    """The paper's relation map; K_L from the centre pixel by default."""

    theta_power = 1
