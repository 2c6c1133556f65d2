"""Helpers shared by the material exporters (``plugins/exporter/``).

The exporters store the maps as 8-bit PNG textures with one encoding each (see
:func:`texture_maps`) and write every file atomically.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torch import Tensor

from nfp.errors import ConfigError
from nfp.io import atomic_write, to_numpy_image
from nfp.physics.svbrdf import SVBRDF


def srgb_encode(x: Tensor) -> Tensor:
    """The sRGB transfer function (IEC 61966-2-1) of linear values, clipped to [0, 1]."""
    x = x.clamp(0, 1)
    return torch.where(x <= 0.0031308, 12.92 * x, 1.055 * x.pow(1 / 2.4) - 0.055)


def srgb_decode(c: Tensor) -> Tensor:
    """The inverse of :func:`srgb_encode`: sRGB-encoded values in [0, 1] to linear."""
    c = c.clamp(0, 1)
    return torch.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def texture_maps(maps: SVBRDF) -> dict[str, Tensor]:
    """The maps of one material as the exporters store them, values in [0, 1].

    normal: ``(n + 1) / 2``, ``(3, H, W)``; diffuse, specular: sRGB-encoded, ``(3, H, W)``
    (glTF requires it for colour textures, and it spends the 8 bits where the eye
    resolves them); roughness: as is, ``(1, H, W)``.

    Raises:
        ValueError: when ``maps`` holds more than one material.
    """
    if maps.batch_size != 1:
        raise ValueError(f"an exporter writes one material, got a batch of {maps.batch_size}")
    return {
        "normal": (maps.n[0] + 1) / 2,
        "diffuse": srgb_encode(maps.d[0]),
        "roughness": maps.r[0].clamp(0, 1),
        "specular": srgb_encode(maps.s[0]),
    }


def png_bytes(image: Tensor) -> bytes:
    """An 8-bit PNG of values in [0, 1] (clipped, rounded to nearest), ``(C, H, W)``, C = 1 or 3."""
    q = np.rint(np.clip(to_numpy_image(image), 0, 1) * 255).astype(np.uint8)
    if q.shape[2] == 3:
        q = cv2.cvtColor(q, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", q)
    if not ok:
        raise ValueError(f"cannot encode a {q.shape} image as PNG")
    return buf.tobytes()


def write_bytes(path: Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; return ``path``."""
    with atomic_write(path) as tmp:
        tmp.write_bytes(data)
    return path


def run_exporters(cfg: DictConfig, maps: SVBRDF, folder: Path, title: str) -> list[Path]:
    """Run the exporters ``cfg.infer.exporters`` names on one material into ``folder``,
    each built from its node ``cfg.exporters.<name>`` (``conf/exporters/default.yaml``).

    ``title`` names the material in the exported files unless the node sets one (runs
    write into a staging folder whose own name means nothing to a user).

    Raises:
        ConfigError: when a named exporter has no node in ``cfg.exporters``.
    """
    from nfp import registry

    written: list[Path] = []
    for name in cfg.infer.exporters:
        if name not in cfg.exporters:
            raise ConfigError(f"infer.exporters names '{name}', which has no config under "
                              f"exporters (configured: {', '.join(cfg.exporters) or 'none'}); "
                              f"add +exporter@exporters.{name}={name}")
        node = OmegaConf.to_container(cfg.exporters[name], resolve=True)
        node["title"] = node.get("title") or title
        written += registry.build("exporter", node)(maps, folder)
    return written
