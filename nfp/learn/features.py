"""Network input features built from the captures and the relation map.

All features are mapped to [-1, 1] (``2 x - 1``) before entering a network, as in the
release. Images are clipped linear captures in [0, 1].
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from nfp.physics.relation import RelationResult, log_flatten

if TYPE_CHECKING:
    from nfp.learn.nets.interfaces import PredictorInputs

# log1p(R_M) is divided by this so that the paper/exact maps (R_M up to ~1e4) land in [0, 1].
RELATION_LOG_SCALE = math.log1p(1e4)


def to_signed(x: Tensor) -> Tensor:
    return x * 2 - 1


def with_log(images: list[Tensor]) -> Tensor:
    """``[images..., lf(images)...]`` concatenated on channels, ``(B, 2 * sum(C), H, W)``."""
    a = torch.cat(images, dim=1)
    return torch.cat([a, log_flatten(a)], dim=1)


def relation_channels(rel: RelationResult, normalised: bool) -> Tensor:
    """``[R, R_log, 1 - M_R]`` in [0, 1], ``(B, 3, H, W)``.

    Args:
        normalised: the relation maps are already in [0, 1] (the ``reference`` variant);
            otherwise R_M is squashed as R / (1 + R) and log1p(R_M) scaled by
            :data:`RELATION_LOG_SCALE`.
    """
    if normalised:
        r, r_log = rel.relation, rel.relation_log
    else:
        r = rel.relation / (1 + rel.relation)
        r_log = (rel.relation_log / RELATION_LOG_SCALE).clamp(0, 1)
    return torch.cat([r, r_log, 1 - rel.mask], dim=1)


def denoiser_input(near: Tensor, far: Tensor) -> Tensor:
    """``2 [near, far, lf(near), lf(far)] - 1``, ``(B, 12, H, W)``."""
    return to_signed(with_log([near, far]))


def image_channels(x: PredictorInputs) -> Tensor:
    """``2 [I_N, I_F, clip(K I_F), raw I_N, raw I_F, lf(...)] - 1``, ``(B, 30, H, W)``.

    K is the relation plugin's per-pixel gain (K_L K_theta for ``paper``, K_L K_theta^3
    for ``exact``).
    """
    gained = (x.relation.gain * x.far).clamp(0, 1)
    return to_signed(with_log([x.near, x.far, gained, x.raw_near, x.raw_far]))


def predictor_channels(x: PredictorInputs, normalised_relation: bool) -> Tensor:
    """Image features then relation features, ``(B, 30 + 3, H, W)``."""
    return torch.cat([image_channels(x),
                      to_signed(relation_channels(x.relation, normalised_relation))], dim=1)
