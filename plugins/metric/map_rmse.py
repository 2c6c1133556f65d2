"""Per-map RMSE (N, D, R, S) in [0, 1] space (CONVENTIONS section 6)."""

from __future__ import annotations

from nfp.physics.metrics import map_rmse
from nfp.physics.svbrdf import SVBRDF
from nfp.registry import register


@register("metric", "map_rmse")
class MapRMSE:
    def __call__(self, pred: SVBRDF, gt: SVBRDF, index: int) -> dict[str, float | None]:
        return dict(map_rmse(pred, gt))
