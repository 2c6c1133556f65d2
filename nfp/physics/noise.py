"""The capture record produced by ``noise`` plugins, and their shared sampling helpers."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

# An ideal capture position: a height h, meaning (0, 0, h), or an (x, y, z) point.
Position = float | Sequence[float]
# A drawn shot height is floored at this fraction of the ideal one: a large negative draw
# cannot put the camera on or under the sample.
MIN_HEIGHT = 0.5


def ideal_position(p: Position) -> Tensor:
    """The ideal flash/camera position as a ``(3,)`` tensor."""
    if isinstance(p, int | float):
        return torch.tensor([0.0, 0.0, float(p)])
    t = torch.as_tensor(list(p), dtype=torch.float32)
    if t.shape != (3,):
        raise ValueError(f"a capture position is a height or (x, y, z), got {p}")
    return t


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


def lognormal(mean: float, std: float, n: int, generator: torch.Generator) -> Tensor:
    """``n`` draws of a log-normal with the given linear-space mean and std, ``(n,)``."""
    s2 = math.log1p((std / mean) ** 2)
    mu = math.log(mean) - s2 / 2
    return torch.exp(mu + math.sqrt(s2) * torch.randn(n, generator=generator))
