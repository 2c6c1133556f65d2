"""Structured-config schemas, registered in Hydra's ConfigStore.

The primary config ``conf/config.yaml`` starts from ``nfp_schema``, so Hydra rejects an
override of a key that does not exist (``capture.nearr=3`` names ``nearr``). Plugin
groups (``relation``, ``noise``, ``material``, ``task``) are open mappings whose ``name``
picks the registry entry; their other keys are the plugin's constructor parameters and
are checked against its signature when it is built (:meth:`nfp.registry.Registry.build`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore

from nfp.capture.quality import QualityConfig


@dataclass
class CaptureConfig:
    """Capture geometry and exposure (distances in half-sample-widths)."""

    near: float = 2.414  # h_N: near-field flash/camera height
    far: float = 10.0  # h_F: far-field height
    resolution: int = 256  # pixels per side of the material square
    lamp_intensity: float = 16.0  # E of the flash
    gamma: float = 2.2  # encoding gamma of LDR captures
    exposure_ratio: float = 1.0  # exposure of the near shot / exposure of the far shot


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
class NfpConfig:
    task: Any = field(default_factory=lambda: {"name": "demo"})
    capture: CaptureConfig = field(default_factory=CaptureConfig)
    input: InputConfig = field(default_factory=InputConfig)
    material: Any = field(default_factory=lambda: {"name": "procedural"})
    relation: Any = field(default_factory=lambda: {"name": "exact"})
    noise: Any = field(default_factory=lambda: {"name": "handheld"})
    denoiser: Any = field(default_factory=lambda: {"name": "nafnet"})
    predictor: Any = field(default_factory=lambda: {"name": "two_branch"})
    model: Any = field(default_factory=dict)  # network sizes shared by the plugins
    data: Any = field(default_factory=dict)  # training / evaluation data
    stage: str = "predictor"  # training stage: denoiser | predictor | joint
    train: Any = field(default_factory=dict)  # optimisation, checkpoints, initialisation
    trainer: Any = field(default_factory=dict)  # passed to lightning.Trainer
    registration: Any = field(default_factory=lambda: {"name": "sift"})  # far -> near
    # Capture check thresholds: a schema, so quality.NAME=VALUE overrides work and typos fail.
    quality: QualityConfig = field(default_factory=QualityConfig)
    infer: Any = field(default_factory=dict)  # task=infer: resolution, tiling, outputs
    camera: Any = field(default_factory=dict)  # task=plan: the phone camera
    checkpoint: str | None = None  # a bundle (or released weights) to evaluate / run
    baseline: Any = None  # a baseline plugin to evaluate instead of a checkpoint
    refiner: Any = field(default_factory=lambda: {"name": "none"})  # test-time refinement
    metrics: Any = field(default_factory=dict)  # metric plugins and their parameters
    exporters: Any = field(default_factory=dict)  # exporter plugins and their parameters
    eval: Any = field(default_factory=dict)  # evaluation set-up
    study: Any = None  # task=experiment: the variants of +experiment=NAME
    seed: int = 0  # seeds python, numpy and torch for the run
    device: str = "cpu"  # cpu | cuda | auto
    albedo_gamma: float = 1.0  # decode stored diffuse/specular with x^gamma at load time
    plugin_dirs: list[str] = field(default_factory=list)  # extra plugin folders
    verbose: bool = False  # print the resolved config at the start of a run


def register_configs() -> None:
    ConfigStore.instance().store(name="nfp_schema", node=NfpConfig)
