"""The pure entry point behind ``python -m nfp``: ``run(cfg)`` dispatches to a task."""

from __future__ import annotations

import logging
import random
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from nfp import plugins, registry
from nfp.errors import ConfigError, NfpError
from nfp.io import atomic_write
from nfp.physics.render import validate_capture

log = logging.getLogger("nfp")
RESOLVED_CONFIG = "config_resolved.yaml"


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def save_resolved_config(cfg: DictConfig, out_dir: Path) -> Path:
    """Write ``config_resolved.yaml`` (interpolations resolved) into the run directory."""
    out_dir.mkdir(parents=True, exist_ok=True)
    dest = out_dir / RESOLVED_CONFIG
    with atomic_write(dest) as tmp:
        tmp.write_text(OmegaConf.to_yaml(cfg, resolve=True))
    return dest


def run(cfg: DictConfig, out_dir: str | Path,
        record: Callable[[Path], None] | None = None) -> Any:
    """Run the task ``cfg.task.name`` with outputs in ``out_dir``.

    Discovers plugins (also ``cfg.plugin_dirs``), checks the capture distances, runs the
    task's ``preflight(cfg, out_dir)`` when it has one (a refusal there leaves
    ``out_dir`` untouched: nothing is written before it), seeds every RNG with
    ``cfg.seed``, saves and logs the resolved config, calls ``record(out_dir)`` (the
    command line writes Hydra's ``.hydra/`` there), then calls the task function
    ``task(cfg, out_dir) -> result``.
    """
    from nfp.app import tasks  # noqa: F401  (registers the built-in tasks; imports this module)

    out_dir = Path(out_dir)
    plugins.discover(cfg.plugin_dirs)
    task = registry.get("task", cfg.task.name)
    validate_capture(cfg.capture.near, cfg.capture.far)
    preflight = getattr(task, "preflight", None)
    if preflight is not None:
        preflight(cfg, out_dir)
    elif not getattr(task, "resumable", False) and (out_dir / RESOLVED_CONFIG).is_file():
        # Tasks without a preflight of their own: an earlier run's folder is refused here,
        # before its config is rewritten (resumable tasks continue the folder's run).
        raise ConfigError(f"{out_dir} already exists and holds an earlier run "
                          f"({RESOLVED_CONFIG}): choose a new hydra.run.dir")
    seed_everything(cfg.seed)
    save_resolved_config(cfg, out_dir)
    if record is not None:
        record(out_dir)
    # Saved as config_resolved.yaml already; the console shows it on request only.
    log.log(logging.INFO if cfg.get("verbose") else logging.DEBUG, "resolved config:\n%s",
            OmegaConf.to_yaml(cfg, resolve=True))
    return task(cfg, out_dir)


def run_cli(cfg: DictConfig, out_dir: str | Path,
            record: Callable[[Path], None] | None = None) -> Any:
    """:func:`run` for the command line: user errors become one line and exit code 2."""
    try:
        return run(cfg, out_dir, record)
    except NfpError as exc:
        print(f"nfp: error: {exc}", file=sys.stderr)
        raise SystemExit(getattr(exc, "exit_code", 2)) from None
