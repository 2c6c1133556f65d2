"""nfp: near/far flash-pair SVBRDF capture, an open implementation of NFPLight."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch

    from nfp.model import MaterialModel

__version__ = "0.1.0"


def load_model(spec: str | Path, weights: str | Path | None = None,
               device: str | torch.device = "cpu") -> MaterialModel:
    """Load an estimator: see :func:`nfp.model.load_model` (imported lazily: torch is heavy)."""
    from nfp.model import load_model as _load

    return _load(spec, weights=weights, device=device)
