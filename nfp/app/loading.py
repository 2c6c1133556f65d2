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
from hydra.errors import HydraException
from omegaconf import DictConfig, OmegaConf
from torch import Tensor

from nfp import plugins, registry
from nfp._resources import CONF_DIR
from nfp.app.config import register_configs
from nfp.errors import ConfigError, InputError, check_choice
from nfp.evaluation.protocol import Method, ModelMethod, RefinedMethod, warn_capture_mismatch
from nfp.learn.detail import DEFAULT_DETAIL, DETAILS
from nfp.learn.fill import DEFAULT_FILL, FILLS
from nfp.learn.inference import DEFAULT_SYMMETRIES, SYMMETRIES, Estimate, estimate
from nfp.learn.model import (
    BUNDLE_FILES,
    MaterialModel,
    build_model,
    checkpoint_path,
    is_bundle,
    load_bundle,
    load_state_strict,
    read_state_dict,
    resolve_device,
    shipped_models,
)
from nfp.learn.refinement import CaptureFacts, Refinement, build


def compose_config(overrides: list[str] | None = None) -> DictConfig:
    """The default run config with Hydra overrides, outside a Hydra app.

    Raises:
        ConfigError: an override Hydra cannot apply (an unknown key or group, a value of
            the wrong type), with Hydra's reason.
    """
    register_configs()
    overrides = list(overrides or [])
    search = plugins.search_path_override(
        plugins.discover(plugins.override_plugin_dirs(overrides)))
    if GlobalHydra.instance().is_initialized():
        GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        try:
            return compose("config", overrides=[*overrides, *([search] if search else [])])
        except HydraException as exc:  # the scripts' one line instead of Hydra's traceback
            cause = exc.__cause__
            reason = f": {str(cause).splitlines()[0]}" if cause and str(cause) else ""
            # Hydra's message, on one line and without its search path listing
            text = str(exc).split("Config search path:")[0]
            message = " ".join(line.strip() for line in text.splitlines() if line.strip())
            raise ConfigError(f"{message}{reason}") from exc


def subset_config(split: str, count: int, inputs: str, overrides: list[str] | None = None
                  ) -> DictConfig:
    """``task=eval``'s config for the first ``count`` materials of ``split`` (``val`` or
    ``test``) with ``inputs`` (``ideal`` or ``handheld``) and no image grid; ``overrides``
    come first (other sets or noise; not the count or the inputs)."""
    size = "val_size" if split == "val" else "test_size"
    return compose_config(["task=eval", *(overrides or []), f"data.{size}={count}",
                           f"eval.inputs={inputs}", "eval.grid_rows=0"])


# The config groups a predictor name is built with on its own (over the defaults).
PRESETS: dict[str, dict[str, str]] = {
    "nfplight_reference": {"relation": "reference", "model": "paper", "denoiser": "none"},
}


def load_model(spec: str | Path | None, weights: str | Path | None = None,
               denoiser_weights: str | Path | None = None,
               device: str | torch.device = "cpu", config: DictConfig | None = None
               ) -> MaterialModel:
    """A ready model, the one loader of every task and of the API.

    Args:
        spec: a bundle folder (or one of its two files); a shipped model's name
            (:func:`checkpoint_path`; ``None``: the default model); a registered predictor
            name (randomly initialised unless ``weights`` is given); or a released weights
            file (``.pth``, ``.ckpt``, ``.safetensors``), whose predictor is the one that
            recognises it (``config_from_weights``, e.g. the variant of
            ``nfplight_reference``).
        weights: weights over the model: one of our bundles, or a released file (raw,
            ``{"params"}``, ``{"state_dict"}``) loaded strictly into the predictor network.
        denoiser_weights: the release's separate denoiser file (``net_denoise_real.pth``),
            loaded strictly into the denoiser network (a released model then gets the
            NAFNet denoiser).
        config: the run config: a model built from a predictor name (given or recognised)
            takes its sections when it selects that predictor (``predictor=NAME``, so
            ``relation.window=20`` counts); else the predictor's :data:`PRESETS` over the
            default config. Bundles carry their own.

    Raises:
        InputError: naming the file: not found, not a bundle, weights no predictor
            recognises or that do not fit the network.
    """
    plugins.discover()
    device = resolve_device(str(device))
    path = checkpoint_path(spec)
    bundle = path.is_dir() or (path.is_file() and path.name in BUNDLE_FILES)
    released_file = path.is_file() and not bundle
    if not (bundle or released_file or str(spec) in registry.registry("predictor")):
        raise not_found(path, spec)
    if released_file:
        if weights is not None:
            raise InputError(path, "is a weights file itself: weights=... goes with a "
                             "predictor name or a bundle")
        weights = path
    state = read_state_dict(weights) if weights is not None and not is_bundle(weights) else None
    if bundle:
        model = load_bundle(path)
    else:
        name = recognising_predictor(state, path) if released_file else str(spec)
        model = build_predictor(name, state, denoiser_weights, config)
    if state is not None:
        load_state_strict(getattr(model.predictor, "net", model.predictor), state, weights)
    elif weights is not None:
        load_state_strict(model, load_bundle(weights).state_dict(), weights)
    if denoiser_weights is not None:
        load_denoiser(model, Path(denoiser_weights))
    return model.to(device)


def load_checkpoint(cfg: DictConfig) -> MaterialModel:
    """The model of a run config: ``checkpoint`` (null: the default model) with
    ``infer.denoiser_weights``, on ``device``, built from ``cfg`` (:func:`load_model`)."""
    return load_model(cfg.get("checkpoint"), denoiser_weights=cfg.infer.get("denoiser_weights"),
                      device=cfg.device, config=cfg)


def not_found(path: Path, spec: str | Path | None) -> InputError:
    """The error for a ``spec`` that names nothing loadable, listing what would be."""
    if spec is None:
        return InputError(path, "checkpoint not found (none given and the default model is "
                          "not installed)")
    return InputError(path, "checkpoint not found (expected a bundle folder, a weights file, "
                      f"a shipped model or a predictor; shipped models: "
                      f"{', '.join(shipped_models()) or 'none installed'}; predictors: "
                      f"{', '.join(registry.registry('predictor').names())})")


def recognising_predictor(state: dict[str, Tensor], path: Path) -> str:
    """The registered predictor whose ``config_from_weights`` recognises released weights."""
    readers = [e for e in registry.registry("predictor").entries()
               if hasattr(e.obj, "config_from_weights")]
    fits = [e.name for e in readers if e.obj.config_from_weights(state)]
    if len(fits) == 1:
        return fits[0]
    if fits:
        raise InputError(path, f"weights recognised by several predictors ({', '.join(fits)}):"
                         f" name one, nfp.load_model(NAME, weights='{path}')")
    keys = sorted(state)
    shown = ", ".join(keys[:3]) + (f", ... ({len(keys)} keys)" if len(keys) > 3 else "")
    raise InputError(path, "weights no predictor recognises (those that read released "
                     f"weights: {', '.join(e.name for e in readers) or 'none'}); its keys: "
                     f"{shown or 'none'}")


def build_predictor(name: str, state: dict[str, Tensor] | None,
                    denoiser_weights: str | Path | None, config: DictConfig | None
                    ) -> MaterialModel:
    """A randomly initialised model around predictor ``name``, configured for ``state``
    (released weights to come) and ``config`` as :func:`load_model` says."""
    fit = getattr(registry.get("predictor", name), "config_from_weights", None)
    fitted = fit(state) if fit is not None and state is not None else []
    if config is not None and OmegaConf.select(config, "predictor.name") == name:
        return build_model(OmegaConf.merge(config, OmegaConf.from_dotlist(fitted)))
    groups = {**PRESETS.get(name, {}), **({"denoiser": "nafnet"} if denoiser_weights else {})}
    return build_model(compose_config([f"predictor={name}",
                                       *(f"{k}={v}" for k, v in groups.items()), *fitted]))


def load_denoiser(model: MaterialModel, path: Path) -> None:
    """The release's denoiser file, strictly into the model's denoiser network."""
    net = getattr(model.denoiser, "net", model.denoiser)
    if next(net.parameters(), None) is None:
        raise InputError(path, "denoiser weights for a model without a denoiser network "
                         f"(denoiser={model.config['denoiser']['name']}): use denoiser=nafnet")
    load_state_strict(net, read_state_dict(path), path)


def group_config(group: str, name: str) -> dict[str, Any]:
    """The config node ``GROUP=NAME`` composes (``conf/GROUP/NAME.yaml`` with its defaults),
    as plain containers: what a script builds a plugin from outside a Hydra run."""
    return OmegaConf.to_container(compose_config([f"{group}={name}"])[group], resolve=True)


def configured(name: str, **params: Any) -> dict[str, Any]:
    """The config of ``refiner=name`` (``conf/refiner/NAME.yaml``) with ``params`` over it."""
    return {**group_config("refiner", name), **params}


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
        facts = CaptureFacts(float(c["near"]), float(c["far"]), model.exposure_ratio)
    if est is None:
        est = estimate(model, near, far, facts.h_near, facts.h_far, facts.exposure_ratio)
    return build(configured(name, **params))(model, near, far, facts, est)


def build_method(cfg: DictConfig) -> tuple[Method, str]:
    """The method ``cfg`` names: ``baseline=NAME`` or ``checkpoint=BUNDLE``, whose
    estimates ``refiner=NAME`` refines (labelled ``BUNDLE + refiner=NAME``)."""
    refiner = build(cfg.get("refiner"))
    if cfg.get("baseline"):
        if refiner.name != "none":
            raise ConfigError(f"refiner={refiner.name} refines a checkpoint's estimate; "
                              f"baseline={cfg.baseline.name} has none (use refiner=none)")
        return registry.build("baseline", cfg.baseline), f"baseline={cfg.baseline.name}"
    if cfg.get("checkpoint"):
        model = load_checkpoint(cfg)
        warn_capture_mismatch(cfg, model.capture, str(cfg.checkpoint))
        symmetries, fill = int(cfg.infer.symmetries), str(cfg.infer.fill)
        detail = str(cfg.infer.detail)
        # checked here, not per material: a bad value must stop the run, not fail each scene
        check_choice("infer.symmetries", symmetries, tuple(SYMMETRIES))
        check_choice("infer.fill", fill, FILLS)
        check_choice("infer.detail", detail, DETAILS)
        label = str(cfg.checkpoint) + (f" x{symmetries} symmetries"
                                       if symmetries != DEFAULT_SYMMETRIES else "") + (
            f" fill={fill}" if fill != DEFAULT_FILL else "") + (
            f" detail={detail}" if detail != DEFAULT_DETAIL else "")
        if refiner.name == "none":
            return ModelMethod(model, symmetries, fill, detail), label
        return (RefinedMethod(model, refiner, CaptureFacts.from_config(cfg),
                              int(cfg.infer.tile), int(cfg.infer.overlap), symmetries, fill,
                              detail),
                f"{label} + refiner={refiner.name}")
    raise ConfigError("task=eval needs checkpoint=BUNDLE or baseline=NAME "
                      f"(baselines: {', '.join(registry.registry('baseline').names())})")
