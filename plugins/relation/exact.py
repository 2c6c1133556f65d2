"""Falloff-corrected relation map (ours): gain K_L K_theta^3.

On a flat sample the diffuse parts of the near and far captures differ by
(h_F/h_N)^2 (cos_N/cos_F)^3 (one cosine from n.l, two from the 1/r^2 falloff), so with
this gain the diffuse term cancels exactly and R_M no longer depends on the albedo.
"""

from __future__ import annotations

from nfp.physics.relation import RelationExtractor
from nfp.registry import register


@register("relation", "exact")
class ExactRelation(RelationExtractor):
    """Albedo-invariant relation map; K_L ``auto`` by default (survives a saturated centre),
    measured over a 16-px centre window (averages capture noise out)."""

    theta_power = 3
    default_kl = "auto"
    default_window = 16
