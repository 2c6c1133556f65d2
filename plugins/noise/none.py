"""No hand-held noise: the ideal co-located captures from (0, 0, h), clipped to [0, 1]."""

from __future__ import annotations

from nfp_plugins.builtin.noise.handheld import HandheldNoise

from nfp.registry import register


@register("noise", "none")
class NoNoise(HandheldNoise):
    """The hand-held model at zero scale: no position offset, no sensor noise."""

    def __init__(self) -> None:
        super().__init__(position_scale=0.0, snr_scale=0.0)
