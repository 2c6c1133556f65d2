"""The capture record produced by ``noise`` plugins."""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor


@dataclass
class Capture:
    """A near/far capture pair as the network would receive it.

    Attributes:
        near, far: clipped linear images ``(B, 3, H, W)`` in [0, 1].
        near_position, far_position: flash/camera positions used, ``(B, 3)``.
        near_sigma, far_sigma: additive noise levels used, ``(B,)``.
    """

    near: Tensor
    far: Tensor
    near_position: Tensor
    far_position: Tensor
    near_sigma: Tensor
    far_sigma: Tensor
