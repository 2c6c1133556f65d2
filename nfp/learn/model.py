"""The whole estimator (denoiser -> relation -> predictor), its bundles and loaders.

A *bundle* is a folder with ``weights.safetensors`` (keys ``denoiser.*``, ``predictor.*``)
and ``config.json`` (the resolved ``denoiser``, ``predictor``, ``relation``, ``capture``
and ``model`` configs plus training facts). It loads without Lightning or Hydra.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from torch import Tensor, nn

from nfp import plugins, registry
from nfp._resources import MODELS_DIR
from nfp.errors import ConfigError, InputError
from nfp.io import atomic_write
from nfp.io.records import write_json
from nfp.learn.fill import DEFAULT_FILL
from nfp.learn.inference import DEFAULT_SYMMETRIES, estimate
from nfp.learn.nets.interfaces import PredictorInputs
from nfp.learn.nets.nafnet import NAFBlock
from nfp.physics.relation import RelationResult
from nfp.physics.svbrdf import SVBRDF

DEFAULT_MODEL = MODELS_DIR / "default"
WEIGHTS_FILE = "weights.safetensors"
CONFIG_FILE = "config.json"
BUNDLE_FILES = (CONFIG_FILE, WEIGHTS_FILE)
BUNDLE_KEYS = ("denoiser", "predictor", "relation", "capture", "model")
BLENDED_KEYS = ("denoiser", "predictor", "capture", "model")  # what two blended models share
# Wrappers and prefixes found in released / third-party checkpoints.
STATE_WRAPPERS = ("params", "state_dict", "params_ema")
STATE_PREFIXES = ("module.", "_orig_mod.")


@dataclass
class ModelOutput:
    """Network-space SVBRDF ``(B, 10, H, W)`` and the intermediate results."""

    svbrdf: Tensor
    near: Tensor  # denoised near (B, 3, H, W)
    far: Tensor
    relation: RelationResult


class MaterialModel(nn.Module):
    """Denoiser, relation extractor and predictor, as a config names them.

    Args:
        denoiser, predictor: plugin modules.
        relation: a relation extractor (not trainable).
        capture: ``near``, ``far`` and ``exposure_ratio`` of the captures it expects.
        config: the bundle config (kept for export).
    """

    def __init__(self, denoiser: nn.Module, predictor: nn.Module, relation: Any,
                 capture: dict[str, float], config: dict[str, Any]) -> None:
        super().__init__()
        self.denoiser, self.predictor, self.relation = denoiser, predictor, relation
        self.capture, self.config = dict(capture), config

    @property
    def exposure_ratio(self) -> float:
        """The near / far exposure ratio of the captures the model was trained with (1 for
        bundles that predate the setting): the one place it is read."""
        return float(self.capture.get("exposure_ratio", 1.0))

    @property
    def resolution(self) -> int:
        """The sample's side in px the model was trained on (its whole-sample view: maps
        at larger sizes get their detail by ``infer.detail``); 256 for bundles that
        predate the setting."""
        return int(self.capture.get("resolution", 256))

    def forward(self, near: Tensor, far: Tensor, raw_near: Tensor | None = None,
                raw_far: Tensor | None = None, denoise: bool = True,
                crop: Tensor | None = None) -> ModelOutput:
        """Estimate the maps from clipped linear captures ``(B, 3, H, W)``.

        Args:
            raw_near, raw_far: the non-denoised images given to the predictor (default:
                the inputs themselves).
            denoise: run the denoiser (stage-1 predictor training passes ideal images and
                ``False``).
            crop: ``(B, 4)`` windows of training crops in their samples (the relation's
                geometry, :meth:`nfp.physics.relation.RelationExtractor.__call__`).
        """
        raw_near = near if raw_near is None else raw_near
        raw_far = far if raw_far is None else raw_far
        h_n, h_f = self.capture["near"], self.capture["far"]
        ratio = self.exposure_ratio
        k_l = self.relation.measure_kl(raw_near, raw_far, h_n, h_f, ratio, crop)
        if denoise:
            near, far = self.denoiser(near, far)
        rel = self.relation(near, far, h_n, h_f, ratio, crop, k_l=k_l, raw=(raw_near, raw_far))
        out = self.predictor(PredictorInputs(near, far, raw_near, raw_far, rel))
        return ModelOutput(out, near, far, rel)

    def predict(self, near: Tensor, far: Tensor, symmetries: int = DEFAULT_SYMMETRIES,
                fill: str = DEFAULT_FILL) -> SVBRDF:
        """Maps of linear ``(B, 3, H, W)`` captures taken as the model was trained (its
        ``capture`` distances and exposure ratio): :func:`nfp.learn.inference.estimate`
        with its defaults (above the training resolution, ``infer.detail``'s), averaged
        over ``symmetries`` (1, 2, 4, 8) symmetries of the square, with ``fill``
        (:mod:`nfp.learn.fill`); the training mode is restored afterwards.

        Raises:
            InputError: inputs :func:`nfp.learn.inference.check_captures` refuses.
        """
        was_training = self.training
        try:
            c = self.capture
            return estimate(self, near, far, float(c["near"]), float(c["far"]),
                            self.exposure_ratio, symmetries=symmetries, fill=fill).svbrdf
        finally:
            self.train(was_training)


def bundle_config(cfg: DictConfig | dict) -> dict[str, Any]:
    """The part of a run config a bundle needs, resolved to plain containers."""
    cfg = OmegaConf.create(cfg) if isinstance(cfg, dict) else cfg
    out = {}
    for key in BUNDLE_KEYS:
        if key not in cfg:
            raise ConfigError(f"cannot build a model: the config has no '{key}' section")
        out[key] = OmegaConf.to_container(cfg[key], resolve=True)
    return out


def build_model(cfg: DictConfig | dict) -> MaterialModel:
    """A :class:`MaterialModel` from a run config (or a bundle config)."""
    plugins.discover()
    conf = bundle_config(cfg)
    return MaterialModel(
        registry.build("denoiser", conf["denoiser"]),
        registry.build("predictor", conf["predictor"]),
        registry.build("relation", conf["relation"]),
        conf["capture"],
        conf,
    )


def save_bundle(model: MaterialModel, folder: str | Path, extra: dict[str, Any] | None = None
                ) -> Path:
    """Write ``weights.safetensors`` and ``config.json`` (atomically) into ``folder``."""
    from safetensors.torch import save_file

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    with atomic_write(folder / WEIGHTS_FILE) as tmp:
        save_file(state, str(tmp))
    write_json(folder / CONFIG_FILE, {**model.config, **(extra or {})})
    return folder


def blend_models(a: MaterialModel, b: MaterialModel, weight: float) -> MaterialModel:
    """The weight interpolation ``(1 - weight) a + weight b`` of two models of one
    architecture (WiSE-FT, Wortsman et al. 2022: a fine-tuned model ``b`` blended with its
    start ``a`` often keeps the gains and loses the regressions). The relation extractor
    (no weights) and the config are ``a``'s, and so are integer buffers (counters).

    Raises:
        ConfigError: ``weight`` outside [0, 1], or the two differ in their networks' configs
            or the capture they were trained for: they cannot be blended.
    """
    if not 0.0 <= weight <= 1.0:
        raise ConfigError(f"a blend weight is in [0, 1], got {weight}")
    differ = [k for k in BLENDED_KEYS if a.config.get(k) != b.config.get(k)]
    if differ:
        raise ConfigError("cannot blend models whose configs differ in "
                          + ", ".join(differ) + " (a blend needs one architecture)")
    mine, theirs = a.state_dict(), b.state_dict()  # one config: the same names and shapes
    blended = build_model(a.config)
    blended.load_state_dict({k: torch.lerp(v, theirs[k].to(v), weight)
                             if v.is_floating_point() else v for k, v in mine.items()})
    return blended


def bundle_folder(path: str | Path) -> Path:
    """The folder of a bundle given as the folder itself or one of its files."""
    path = Path(path).expanduser()
    return path.parent if path.name in BUNDLE_FILES and not path.is_dir() else path


def is_bundle(path: str | Path) -> bool:
    """``path`` is a bundle (a folder holding both of :data:`BUNDLE_FILES`) or one of its
    two files."""
    folder = bundle_folder(path)
    return all((folder / f).is_file() for f in BUNDLE_FILES)


def checkpoint_path(spec: str | Path | None) -> Path:
    """Where a ``checkpoint=`` value points: ``None`` is the default model, the name of a
    shipped model (a folder of ``nfp/models``, e.g. ``predictor_only``) is that bundle,
    anything else a path."""
    if not spec:
        return DEFAULT_MODEL
    path = Path(spec).expanduser()
    shipped = MODELS_DIR / str(spec)
    if not path.exists() and "/" not in str(spec) and (shipped / CONFIG_FILE).is_file():
        return shipped
    return path


def shipped_models() -> list[str]:
    """Names of the shipped models (``checkpoint=NAME``)."""
    if not MODELS_DIR.is_dir():
        return []
    return sorted(d.name for d in MODELS_DIR.iterdir() if (d / CONFIG_FILE).is_file())


def load_bundle(path: str | Path, device: str | torch.device = "cpu") -> MaterialModel:
    """A model from a bundle folder (or its ``weights.safetensors`` / ``config.json``)."""
    from safetensors.torch import load_file

    folder = bundle_folder(path)
    if not folder.exists():
        raise InputError(folder, "bundle not found")
    missing = [f for f in BUNDLE_FILES if not (folder / f).is_file()]
    if missing:
        raise InputError(folder, f"is not a bundle: it has no {' and no '.join(missing)} (a "
                         "bundle folder holds config.json and weights.safetensors)")
    cfg_file, weights = folder / CONFIG_FILE, folder / WEIGHTS_FILE
    try:
        conf = json.loads(cfg_file.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(cfg_file, f"not valid JSON: {exc}") from None
    model = build_model(conf)
    try:
        state = load_file(str(weights))
    except Exception as exc:  # safetensors raises its own error types
        raise InputError(weights, f"not a readable safetensors file: {exc}") from None
    load_state_strict(model, state, weights)
    return model.to(device)


def read_state_dict(path: str | Path) -> dict[str, Tensor]:
    """A state dict from a ``.pth``/``.ckpt``/``.safetensors`` file, unwrapped.

    Accepts a raw state dict, ``{"params": ...}``, ``{"state_dict": ...}`` (Lightning);
    strips ``module.`` / ``_orig_mod.`` prefixes and drops ``step_counter`` entries.
    Loading is ``weights_only`` (no code runs from the file).
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(path, "is a folder, not a weights file (nor a bundle: a bundle folder "
                         "holds config.json and weights.safetensors)")
    if not path.is_file():
        raise InputError(path, "weights file not found")
    if path.stat().st_size == 0:
        raise InputError(path, "is empty (0 bytes)")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        try:
            state: Any = load_file(str(path))
        except Exception as exc:  # safetensors raises its own error types
            raise InputError(path, f"not a readable safetensors file: {_reason(exc)}") from None
    else:
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:
            raise InputError(path, f"not a loadable torch checkpoint: {_reason(exc)}") from None
    if isinstance(state, dict):
        for key in STATE_WRAPPERS:
            if key in state and isinstance(state[key], dict):
                state = state[key]
                break
    if not isinstance(state, dict) or not all(isinstance(v, Tensor) for v in state.values()):
        raise InputError(path, "does not hold a state dict of tensors")
    clean = {}
    for key, value in state.items():
        if "step_counter" in key:
            continue
        for prefix in STATE_PREFIXES:
            key = key.replace(prefix, "")
        clean[key] = value
    return clean


def _reason(exc: Exception) -> str:
    """One line for a loader's exception: torch's ``weights_only`` refusal is six lines
    of advice around the actual reason, and some errors have no message at all."""
    text = str(exc)
    if "Unsupported global" in text:
        return ("it holds Python objects other than tensors (nfp loads weights only, no code "
                "from the file)")
    text = text.split("WeightsUnpickler error:", 1)[-1]
    line = next((ln.strip() for ln in text.splitlines() if ln.strip()), "")
    return f"{type(exc).__name__}: {line}" if line else f"{type(exc).__name__} (damaged file?)"


def load_state_strict(module: nn.Module, state: dict[str, Tensor], source: str | Path) -> None:
    """``load_state_dict(strict=True)`` with an error naming the file and the key mismatch."""
    own = module.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    wrong = sorted(k for k in set(own) & set(state) if own[k].shape != state[k].shape)
    if missing or unexpected or wrong:
        parts = []
        for label, keys in (("missing", missing), ("unexpected", unexpected),
                            ("wrong shape", wrong)):
            if keys:
                shown = ", ".join(keys[:5]) + (f", ... ({len(keys)} in all)" if len(keys) > 5
                                              else "")
                parts.append(f"{label} keys: {shown}")
        raise InputError(source, "weights do not match the network (" + "; ".join(parts) + ")")
    module.load_state_dict(state, strict=True)


def load_state_grown(module: nn.Module, state: dict[str, Tensor], source: str | Path) -> list[str]:
    """Load the weights of a network with fewer NAFBlocks per stage into ``module``.

    Every NAFBlock the weights lack (the later blocks of a stage that grew) starts as an
    identity, its residual scales ``beta`` and ``gamma`` zero, so the grown network computes
    exactly what the source did; anything else must match as in :func:`load_state_strict`.
    Returns the added blocks' parameter names (training gives them their own lr).

    Raises:
        InputError: naming ``source``: the weights fit no growth of the source's network.
    """
    added = [name for name, sub in module.named_modules()
             if isinstance(sub, NAFBlock) and not any(k.startswith(f"{name}.") for k in state)]
    if len(added) == sum(isinstance(sub, NAFBlock) for sub in module.modules()):
        raise InputError(source, "shares no NAFBlock with the network it should grow into")
    filled = dict(state)
    own = module.state_dict()
    for name in added:
        for key in ("beta", "gamma"):
            own[f"{name}.{key}"].zero_()  # state_dict tensors share the parameters' storage
        filled.update({k: v for k, v in own.items() if k.startswith(f"{name}.")})
    load_state_strict(module, filled, source)
    return [n for n, _ in module.named_parameters() if any(n.startswith(f"{b}.") for b in added)]


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"device={name} was asked for, but torch sees no CUDA device")
    return torch.device(name)
