"""Models and refiners by name: the config composition behind the Python API.

:func:`load_model` is the one loader every task and the API use; :func:`compose_config`
composes the run config outside a Hydra app (as ``python -m nfp`` would).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig, OmegaConf
from torch import Tensor

from nfp import plugins, registry
from nfp._resources import CONF_DIR
from nfp.app.config import register_configs
from nfp.errors import InputError
from nfp.learn.inference import Estimate, estimate
from nfp.learn.model import (
    MaterialModel,
    build_model,
    checkpoint_path,
    is_bundle,
    load_bundle,
    load_state_strict,
    read_state_dict,
    resolve_device,
)
from nfp.learn.refinement import CaptureFacts, Refinement, build


def compose_config(overrides: list[str] | None = None) -> DictConfig:
    """The default run config with Hydra overrides, outside a Hydra app."""
    register_configs()
    overrides = list(overrides or [])
    search = plugins.search_path_override(
        plugins.discover(plugins.override_plugin_dirs(overrides)))
    if GlobalHydra.instance().is_initialized():
        GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("config", overrides=[*overrides, *([search] if search else [])])


# Config overrides that make a predictor name loadable on its own.
PRESETS: dict[str, list[str]] = {
    "nfplight_reference": ["relation=reference", "model=paper", "denoiser=none"],
}


def load_model(spec: str | Path, weights: str | Path | None = None,
               device: str | torch.device = "cpu") -> MaterialModel:
    """A ready model: ``spec`` is a bundle path or a registered predictor name.

    Args:
        spec: a bundle folder/file, a shipped model's name (:func:`checkpoint_path`), or
            a predictor name (built from the default config, randomly initialised unless
            ``weights`` is given).
        weights: one of our bundles, or a released ``.pth`` (raw, ``{"params"}``,
            ``{"state_dict"}``) loaded strictly into the predictor network.
    """

    device = resolve_device(str(device))
    path = checkpoint_path(spec)
    if path.is_file() and not is_bundle(path):
        raise InputError(path, "is a weights file, not a bundle (a folder with config.json "
                         "and weights.safetensors): load released weights with "
                         f"nfp.load_model(PREDICTOR, weights='{path}'), e.g. PREDICTOR = "
                         "'nfplight_reference'")
    wpath = Path(weights) if weights is not None else None
    released = read_state_dict(wpath) if wpath is not None and not is_bundle(wpath) else None
    if path.exists():
        model = load_bundle(path, device)
    else:
        plugins.discover()
        if spec not in registry.registry("predictor"):
            known = ", ".join(registry.registry("predictor").names())
            if "/" in str(spec) or path.suffix:
                raise InputError(path, f"checkpoint not found (expected a bundle folder, or a "
                                 f"predictor name: {known})")
            registry.get("predictor", str(spec))  # raises, listing the known names
        # A predictor may read its configuration off released weights (e.g. which variant).
        fit = getattr(registry.get("predictor", str(spec)), "config_from_weights", None)
        fitted = fit(released) if fit is not None and released is not None else []
        cfg = compose_config([f"predictor={spec}", *PRESETS.get(str(spec), []), *fitted])
        model = build_model(cfg)
    if wpath is not None and released is None:
        model.load_state_dict(load_bundle(wpath).state_dict())
    elif wpath is not None:
        target = getattr(model.predictor, "net", model.predictor)
        load_state_strict(target, released, wpath)
    return model.to(device)


def configured(name: str, **params: Any) -> dict[str, Any]:
    """The config of ``refiner=name`` (``conf/refiner/NAME.yaml``) with ``params`` over it."""
    node = OmegaConf.to_container(compose_config([f"refiner={name}"]).refiner, resolve=True)
    return {**node, **params}


def refine(model: MaterialModel, near: Tensor, far: Tensor, est: Estimate | None = None,
           name: str = "maps", facts: CaptureFacts | None = None, **params: Any) -> Refinement:
    """Refine the model's estimate of linear captures ``(1, 3, H, W)`` (the Python API).

    Args:
        est: the network's estimate (:func:`nfp.learn.inference.estimate`); ``None``: made here.
        name: the refiner plugin (``maps``, ``network``, ``none``).
        facts: the capture; ``None``: the model's training capture (8-bit, gamma 2.2).
        params: the refiner's parameters over those of ``conf/refiner/NAME.yaml``.
    """
    if facts is None:
        c = model.capture
        facts = CaptureFacts(float(c["near"]), float(c["far"]),
                             float(c.get("exposure_ratio", 1.0)))
    if est is None:
        est = estimate(model, near, far, facts.h_near, facts.h_far, facts.exposure_ratio)
    return build(configured(name, **params))(model, near, far, facts, est)
