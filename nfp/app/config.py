"""Structured-config schemas, registered in Hydra's ConfigStore.

The primary config ``conf/config.yaml`` starts from ``nfp_schema``, so Hydra rejects a key
that does not exist, in an override or a YAML file (``capture.nearr=3`` names ``nearr``).

Every value has one home:

- sections chosen as a config group (``capture``, ``model``, ``data``; ``scale`` sets the
  budget: ``train.steps``, ``train.val_every``, ``train.ckpt_every``, ``data.batch_size``,
  ``data.resolution``) are typed here with no value (``MISSING``): their values are the
  group option's YAML, and a value no option sets is an error, not a silent default;
- the other sections (``input``, ``infer``, ``camera``, ``eval``, ``train``, ``quality``
  and the top-level keys) have their defaults here; ``conf/config.yaml`` only wires
  them (interpolations such as ``quality.gamma: ${capture.gamma}``).

Plugin groups (``relation``, ``noise``, ``registration``, ``exporters.<name>``, ...) are
open mappings whose ``name`` picks the registry entry; their other keys are the plugin's
constructor parameters, set in ``conf/<kind>/<name>.yaml`` and checked against its
signature when it is built (:meth:`nfp.registry.Registry.build`). ``trainer`` is open too:
its keys are ``lightning.Trainer`` arguments.
"""

from __future__ import annotations

import dataclasses
import difflib
import typing
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from nfp.capture.quality import QualityConfig
from nfp.errors import ConfigError


@dataclass
class CaptureConfig:
    """Capture geometry and exposure (distances in half-sample-widths); values in
    ``conf/capture/{synthetic,real}.yaml``."""

    near: float = MISSING  # h_N: near-field flash/camera height
    far: float = MISSING  # h_F: far-field height
    resolution: int = MISSING  # pixels per side of the material square
    lamp_intensity: float = MISSING  # E of the flash
    gamma: float = MISSING  # encoding gamma of LDR captures
    exposure_ratio: float = MISSING  # exposure of the near shot / exposure of the far shot


@dataclass
class InputConfig:
    """Files a task reads (each task documents which it uses)."""

    maps: str | None = None  # five-panel PNG or folder of maps
    resize: bool = False  # resample maps smaller than capture.resolution instead of failing
    sweep: str | None = None  # task=aggregate: a multirun folder
    near: str | None = None  # task=register / task=infer: the near-field photo
    far: str | None = None  # ... and the far-field photo
    dir: str | None = None  # task=infer: a folder of pairs, one sub-folder each


@dataclass
class ModelConfig:
    """Network sizes shared by the plugins (``sizes: ${model}``); values in
    ``conf/model/{small,paper}.yaml``."""

    width: int = MISSING  # channels of the first level
    enc_blocks: list[int] = MISSING  # NAF blocks per encoder level
    middle_blocks: int = MISSING  # NAF blocks at the bottom
    dec_blocks: list[int] = MISSING  # NAF blocks per decoder level


@dataclass
class DataConfig:
    """Training and evaluation data (``nfp.learn.data``); values in ``conf/data/*.yaml``
    (documented there) and, for the budget, ``conf/scale/*.yaml``."""

    sources: list[Any] = MISSING  # weighted training mix: {kind: material | folder, ...}
    val_sources: list[Any] = MISSING  # validation set (checkpoints are chosen on it)
    eval_sources: list[Any] = MISSING  # test set
    root: str | None = MISSING  # a Deschaintre-format folder
    seed: int = MISSING
    val_seed: int = MISSING
    test_seed: int = MISSING
    val_size: int = MISSING
    test_size: int | None = MISSING  # null: every file of the folder source
    resolution: int = MISSING  # training/validation crop size (scale=)
    sample_size: int = MISSING
    batch_size: int = MISSING  # (scale=)
    num_workers: int = MISSING
    bank: int = MISSING
    bank_workers: int = MISSING
    clean_fraction: float = MISSING
    # > 0: the clean captures' far shot is still taken from a height drawn N(h_F, this)
    # (the one offset the photos do not tell; MODEL_CARD.md, session 35)
    clean_far_std: float = 0.0
    curriculum: list[Any] = MISSING
    inputs: str = MISSING  # near_far | near_near | far_far
    second_offset: float = MISSING
    quantize_bits: int = MISSING


@dataclass
class TrainInit:
    """Joint stage: stage-1 results (bundle folders or ``.ckpt`` files)."""

    denoiser: str | None = None
    predictor: str | None = None
    # the network may hold more NAFBlocks per stage than these weights (predictor.sizes=
    # {...} with more blocks): the added ones start as identities, so training extends the
    # shipped model's function with capacity (their lr: train.part_lr.grown)
    grow: bool = False


@dataclass
class TrainConfig:
    """Optimisation, checkpoints and initialisation of ``task=train``; the budget
    (``steps``, ``val_every``, ``ckpt_every``) comes from ``scale=``."""

    steps: dict[str, int] = MISSING  # per stage: {denoiser: N, predictor: N, joint: N}
    max_steps: int = "${train.steps.${stage}}"  # type: ignore[assignment]  (resolved)
    lr: float | None = None  # null: 5e-4 in stage 1, 1e-4 in the joint stage (cosine to lr_min)
    lr_min: float = 1.0e-5
    val_every: int = MISSING  # validation every N steps
    ckpt_every: int = MISSING  # checkpoint every N steps (checkpoints/last.ckpt is always kept)
    resume: bool = False  # continue from checkpoints/last.ckpt of this hydra.run.dir
    render_weight: float = 1.0  # joint stage: weight of the rendering loss
    render_views: int = 3  # joint stage: random light/view configurations per sample
    denoise_weight: float = 0.0  # joint stage: weight of the denoiser's L1 to clean captures
    clean_weight: float = 0.0  # joint stage: that L1, relative, on the clean samples only
    saturated_weight: float = 1.0  # predictor/joint stages: maps' L1 weight under a clipped near
    saturated_region: str = "near"  # near: all of it | far_unclipped: where the far is not
    halo_weight: float = 1.0  # predictor/joint stages: maps' L1 weight on the ring around it
    halo_margin: int = 24  # px: that ring's width past the highlight (training.HALO_MARGIN)
    normal_weight: float = 0.0  # predictor/joint stages: weight of the normals' angular loss
    # predictor/joint stages: per-map weights of the maps' L1 (train.map_weights.specular=2)
    # (the names of nfp.physics.svbrdf.MAP_NAMES, spelled out: the schema imports no torch)
    map_weights: dict[str, float] = field(default_factory=lambda: dict.fromkeys(
        ("normal", "diffuse", "roughness", "specular"), 1.0))
    stage1_render_weight: float = 0.0  # predictor stage: weight of the rendering loss
    # joint stage: each network's lr (and lr_min) as a multiple of train.lr: a predictor
    # refitting to a changed denoiser can move faster than the denoiser it follows
    # (grown: the NAFBlocks added by train.init.grow, which start from random weights)
    part_lr: dict[str, float] = field(default_factory=lambda: dict.fromkeys(
        ("denoiser", "predictor", "grown"), 1.0))
    ema: float = 0.0  # decay of the weights' moving average for validation and bundle (0: off)
    # stop after this many minutes (then bundle, like a finish); the lr cosine ends by then
    # too, or at the last step if that comes first (nfp.learn.training.BudgetCosine)
    max_minutes: float | None = None
    threads: int | None = None  # torch threads of the training process (null: torch's default)
    # glibc: serve every allocation from the heap and keep freed memory for reuse (the
    # 256-px recipe's step 1.2x faster with two trainings side by side; nfp.learn.allocator). No
    # effect with other C libraries.
    keep_freed_memory: bool = True
    init: TrainInit = field(default_factory=TrainInit)


@dataclass
class InferConfig:
    """``task=infer`` (and the demo's exports)."""

    # Working resolution (the maps' size) in px, or native: the material square's own
    # side in the near photo (at most 4096). Any: task=infer checks it and says what it
    # must be.
    resolution: Any = 256
    # Tile size of tiled inference: with the overlap, tiles advance by 256 px, so
    # power-of-two images tile with no partial tiles (time grows with the pixel count).
    tile: int = 288
    overlap: int = 32  # overlap of neighbouring tiles, blended with a raised cosine
    # 1, 2, 4 or 8: average the maps over that many symmetries of the square (a test-time
    # ensemble at that many times the cost; MODEL_CARD.md has what it buys). The default is
    # nfp.learn.inference.DEFAULT_SYMMETRIES (a test checks they agree).
    symmetries: int = 2
    # uniform: as clipped, then photos a constant material explains get that constant's
    # maps (nfp.learn.uniform) | clipped: where both photos are over-exposed
    # (they hold nothing there), fill the maps from around it | none: keep the network's
    # guess (nfp.learn.fill; default there too)
    fill: str = "uniform"
    # Above the model's training resolution (256 px), where the maps' detail comes from
    # (nfp.learn.detail): guided: the whole sample at 256 and 512 px, the normal and
    # diffuse maps then following the near photo's edges | band: without the edges |
    # upsample: 256 px only | tiles: the network on full-resolution tiles (its levels
    # drift tile to tile: 1.8-3.5x the diffuse, roughness and specular error at 1024 px)
    detail: str = "guided"
    # refuse photos declared (or, infer.heights, measured) at other capture distances
    # than the model's
    strict: bool = False
    # Where the shots' heights come from: auto: measured from the EXIF focal lengths and
    # the registration (nfp.capture.heights) where both photos have a 35-mm equivalent
    # focal length, else capture.near/far | measured: an error where they cannot be |
    # declared: capture.near/far
    heights: str = "auto"
    # Exporter plugins run after the maps are written (their configs: exporters.<name>).
    exporters: list[str] = field(default_factory=lambda: ["gltf", "viewer"])
    denoiser_weights: str | None = None  # a released checkpoint's denoiser file


@dataclass
class CameraConfig:
    """``task=plan``: the phone camera, by ``fov`` or ``focal_mm`` + ``sensor_mm``."""

    fov: float | None = None  # diagonal field of view, degrees
    aspect: float = 1.3333  # photo aspect ratio (4:3 phones)
    focal_mm: float | None = None
    sensor_mm: float | None = None  # the sensor's short side
    sample_cm: float = 10.0  # side of the sample square


@dataclass
class EvalConfig:
    """``task=eval`` set-up (CONVENTIONS section 6)."""

    resolution: int = 256  # test crops (the protocol's 256)
    inputs: str = "ideal"  # ideal | handheld: the captures the methods receive
    grid_rows: int = 6  # materials shown in grid.png


@dataclass
class NfpConfig:
    # Plugin groups (conf/<kind>/): the chosen option's YAML is the node.
    task: Any = MISSING
    material: Any = MISSING
    relation: Any = MISSING
    noise: Any = MISSING
    denoiser: Any = MISSING
    predictor: Any = MISSING
    registration: Any = MISSING  # real photos: far -> near
    refiner: Any = MISSING  # test-time refinement
    baseline: Any = None  # task=eval: a baseline plugin instead of a checkpoint
    metrics: Any = MISSING  # metric plugins run by task=eval, by label
    exporters: Any = MISSING  # exporter plugins' configs, by name (infer.exporters runs them)
    trainer: Any = MISSING  # lightning.Trainer keyword arguments
    study: Any = None  # task=experiment: the variants of +experiment=NAME
    capture: CaptureConfig = field(default_factory=CaptureConfig)
    input: InputConfig = field(default_factory=InputConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    data: DataConfig = field(default_factory=DataConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    infer: InferConfig = field(default_factory=InferConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    # Capture check thresholds: quality.NAME=VALUE overrides work and typos fail.
    quality: QualityConfig = field(default_factory=QualityConfig)
    stage: str = "predictor"  # training stage: denoiser | predictor | joint
    checkpoint: str | None = None  # task=eval / infer: a bundle (or released weights)
    seed: int = 0  # seeds python, numpy and torch for the run
    device: str = "cpu"  # cpu | cuda | auto
    albedo_gamma: float = 1.0  # decode stored diffuse/specular with x^gamma at load time
    plugin_dirs: list[str] = field(default_factory=list)  # extra plugin folders
    verbose: bool = False  # print the resolved config (always saved as config_resolved.yaml)


def register_configs() -> None:
    ConfigStore.instance().store(name="nfp_schema", node=NfpConfig)


def check_overrides(overrides: Sequence[str]) -> None:
    """Refuse, in one line, a command-line override of a key that a typed section lacks.

    Hydra rejects ``train.lr_mn=1`` in a multi-line report, and lets ``+train.lr_mn=1``
    past the schema; both end here with the section's keys and the closest one.

    Raises:
        ConfigError: naming the key, the section and its known keys.
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parser = OverridesParser.create()
    for arg in overrides:
        if arg.startswith("-") or "=" not in arg:
            continue  # Hydra's own flags (-m, --cfg job)
        try:
            (override,) = parser.parse_overrides([arg])
        except Exception:  # a malformed override: Hydra reports it
            continue
        parts = override.key_or_group.split(".")
        if override.package is None and len(parts) > 1 and parts[0] != "hydra":
            _check_key(parts)


def _check_key(parts: list[str]) -> None:
    node: Any = NfpConfig
    for depth, part in enumerate(parts):
        if not dataclasses.is_dataclass(node):
            return  # an open mapping (a plugin's node): its plugin checks the keys
        hints = typing.get_type_hints(node)
        if part not in hints:
            section = ".".join(parts[:depth]) or "the config"
            known = sorted(hints)
            close = difflib.get_close_matches(part, known, n=1)
            hint = f"did you mean '{close[0]}'? " if close else ""
            raise ConfigError(f"unknown key '{'.'.join(parts)}': {section} ({node.__name__}) "
                              f"has no '{part}'; {hint}known: {', '.join(known)}")
        node = hints[part]
