"""nfp: near/far flash-pair SVBRDF capture, an open implementation of NFPLight."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch
    from omegaconf import DictConfig

    from nfp.learn.inference import Estimate
    from nfp.learn.model import MaterialModel
    from nfp.learn.refinement import CaptureFacts, Refinement

__version__ = "0.1.0"


def load_model(spec: str | Path | None, weights: str | Path | None = None,
               denoiser_weights: str | Path | None = None,
               device: str | torch.device = "cpu", config: DictConfig | None = None
               ) -> MaterialModel:
    """Load an estimator (a bundle, a shipped model's name, a predictor name or a released
    weights file): see :func:`nfp.app.loading.load_model` (imported lazily)."""
    from nfp.app.loading import load_model as _load

    return _load(spec, weights, denoiser_weights, device, config)


def refine(model: MaterialModel, near: torch.Tensor, far: torch.Tensor,
           estimate: Estimate | None = None, name: str = "maps",
           facts: CaptureFacts | None = None, **params: object) -> Refinement:
    """Fit the model's estimate to the captures: see :func:`nfp.app.loading.refine`."""
    from nfp.app.loading import refine as _refine

    return _refine(model, near, far, estimate, name, facts, **params)
