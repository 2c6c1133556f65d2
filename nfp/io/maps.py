"""Loading and saving SVBRDF maps: map folders and Deschaintre 2018 five-panel PNGs.

Stored encodings (CONVENTIONS section 2), the same for every file format so that a
folder written by :func:`save_maps_folder` loads back unchanged:

- normal: ``(n + 1) / 2`` in RGB, decoded as ``2 x - 1`` and renormalised. This holds
  for EXR files too, although EXR could store signed values.
- roughness: one channel, or three whose mean is taken.
- diffuse, specular: RGB, or one channel repeated to three.
- an alpha channel is ignored.

``albedo_gamma`` (the configuration switch ``1.0 | 2.2``) is applied here and nowhere
else: diffuse and specular become ``x ** albedo_gamma`` at load time.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig
from torch import Tensor

from nfp import registry
from nfp.errors import ConfigError, InputError
from nfp.io.images import read_image, write_exr, write_png
from nfp.physics.svbrdf import MAP_NAMES, SVBRDF, normalize

MAP_FORMATS: tuple[str, ...] = ("png", "exr")
PANEL_NAMES: tuple[str, ...] = ("rendering", *MAP_NAMES)


# ---- decoding shared by all loaders ------------------------------------------------
def _decode_map(name: str, image: np.ndarray, source: Path) -> Tensor:
    """One stored map ``(H, W, C)`` → its SVBRDF tensor ``(1, C', H, W)`` (no gamma yet)."""
    if image.shape[2] not in (1, 3, 4):
        raise InputError(source, f"{name} map has {image.shape[2]} channels, "
                         "expected 1, 3 or 4")
    t = torch.from_numpy(np.ascontiguousarray(image[:, :, :3].transpose(2, 0, 1)))[None]
    if name == "normal":
        if t.shape[1] != 3:
            raise InputError(source, "normal map has 1 channel, expected 3 (RGB)")
        return normalize(t * 2 - 1)
    if name == "roughness":
        return t.mean(dim=1, keepdim=True)
    return t.expand(-1, 3, -1, -1).clone() if t.shape[1] == 1 else t


def _build(maps: dict[str, Tensor], source: Path, albedo_gamma: float) -> SVBRDF:
    """Validate the decoded maps and apply ``albedo_gamma`` to diffuse and specular."""
    if albedo_gamma <= 0:
        raise ConfigError(f"albedo_gamma must be positive, got {albedo_gamma}")
    svbrdf = SVBRDF.from_maps(maps).validate(str(source))
    if albedo_gamma == 1.0:
        return svbrdf
    # After validation, so out-of-range values are reported as such rather than turning
    # into NaN; the clamp only removes validate's tolerance, and x**g keeps [0, 1].
    d, s = (t.clamp(0, 1) ** albedo_gamma for t in (svbrdf.d, svbrdf.s))
    return SVBRDF(svbrdf.n, d, svbrdf.r, s)


# ---- map folders -------------------------------------------------------------------
def _find_map(folder: Path, name: str) -> Path:
    """The single ``name.png`` or ``name.exr`` in ``folder``."""
    candidates = [f"{name}.{fmt}" for fmt in MAP_FORMATS]
    found = [folder / c for c in candidates if (folder / c).is_file()]
    if not found:
        raise InputError(folder, f"missing {name} map (looked for {', '.join(candidates)})")
    if len(found) > 1:
        raise InputError(folder, f"ambiguous {name} map: both "
                         f"{' and '.join(p.name for p in found)} exist")
    return found[0]


def load_maps_folder(folder: str | Path, albedo_gamma: float = 1.0) -> SVBRDF:
    """Load ``normal``, ``diffuse``, ``roughness``, ``specular`` (``.png`` or ``.exr``).

    Returns:
        A validated float32 SVBRDF with B = 1, maps ``(1, C, H, W)``.

    Raises:
        InputError: a missing or ambiguous map, maps of different sizes, or any file or
            value problem, naming the folder or file.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, "no such folder")
    files = {name: _find_map(folder, name) for name in MAP_NAMES}
    maps = {name: _decode_map(name, read_image(file), file) for name, file in files.items()}
    ref = MAP_NAMES[0]
    h0, w0 = maps[ref].shape[-2:]
    for name, t in maps.items():
        h, w = t.shape[-2:]
        if (h, w) != (h0, w0):
            raise InputError(files[name], f"size {w}×{h} differs from {files[ref].name} "
                             f"({w0}×{h0})")
    return _build(maps, folder, albedo_gamma)


def save_maps_folder(
    svbrdf: SVBRDF,
    folder: str | Path,
    formats: Iterable[str] = ("png",),
    bits: int = 16,
) -> list[Path]:
    """Write ``<map>.<format>`` for each map and format; the inverse of :func:`load_maps_folder`.

    Normals are stored as ``(n + 1) / 2``. Writing both formats into one folder makes
    it ambiguous for :func:`load_maps_folder`, hence the PNG-only default.

    Args:
        svbrdf: a single material, maps ``(1, C, H, W)``.
        formats: any of ``"png"`` (``bits``-bit) and ``"exr"`` (float32, lossless).

    Returns:
        The written paths, maps in ``MAP_NAMES`` order, formats in the given order.
    """
    formats = tuple(formats)
    if svbrdf.batch_size != 1:
        raise ValueError(f"save_maps_folder writes one material, got a batch of "
                         f"{svbrdf.batch_size}")
    unknown = sorted(set(formats) - set(MAP_FORMATS))
    if unknown:
        raise ValueError(f"unknown map formats {unknown} (expected {', '.join(MAP_FORMATS)})")
    folder = Path(folder)
    stored = svbrdf.maps() | {"normal": (svbrdf.n + 1) / 2}
    written = []
    for name, t in stored.items():
        for fmt in formats:
            path = folder / f"{name}.{fmt}"
            written.append(write_png(path, t, bits) if fmt == "png" else write_exr(path, t))
    return written


# ---- Deschaintre 2018 five-panel files ---------------------------------------------
def load_deschaintre_panels(path: str | Path) -> dict[str, np.ndarray]:
    """The five panels of a Deschaintre 2018 file, as stored.

    Returns:
        ``PANEL_NAMES`` → float32 ``(S, S, C)`` views, S = image height.

    Raises:
        InputError: an unreadable file, or a width other than 5 × height.
    """
    image = read_image(path)
    h, w = image.shape[:2]
    if w != 5 * h:
        raise InputError(path, f"expected 5 square panels (width 5 × height), got {w}×{h}")
    return {name: image[:, i * h:(i + 1) * h] for i, name in enumerate(PANEL_NAMES)}


def load_deschaintre(path: str | Path, albedo_gamma: float = 1.0) -> SVBRDF:
    """Load the SVBRDF of a Deschaintre 2018 five-panel PNG (the rendering is skipped).

    Returns:
        A validated float32 SVBRDF with B = 1, maps ``(1, C, S, S)``, S = image height.
    """
    path = Path(path)
    panels = load_deschaintre_panels(path)
    maps = {name: _decode_map(name, panels[name], path) for name in MAP_NAMES}
    return _build(maps, path, albedo_gamma)


def load_material(path: str | Path, albedo_gamma: float = 1.0) -> SVBRDF:
    """A map folder (:func:`load_maps_folder`) or a five-panel file (:func:`load_deschaintre`)."""
    path = Path(path)
    if path.is_dir():
        return load_maps_folder(path, albedo_gamma)
    if path.is_file():
        return load_deschaintre(path, albedo_gamma)
    raise InputError(path, "no such file or folder")


def material_from_config(cfg: DictConfig) -> tuple[SVBRDF, str]:
    """The material a task works on, at ``capture.resolution``, and a description of it.

    ``input.maps`` (a five-panel PNG or a maps folder) wins over the ``material`` source;
    larger maps are centre-cropped (the test protocol), smaller ones are an error unless
    ``input.resize=true``.
    """
    res = cfg.capture.resolution
    if cfg.input.maps:
        path = Path(cfg.input.maps).expanduser()
        svbrdf = load_material(path, albedo_gamma=cfg.albedo_gamma)
        h, w = svbrdf.resolution
        if min(h, w) < res:
            if not cfg.input.resize:
                raise InputError(path, f"maps are {w}x{h}, smaller than capture.resolution={res}"
                                 " (set input.resize=true to upsample, or lower the resolution)")
            svbrdf = svbrdf.resize(res)
        elif (h, w) != (res, res):
            svbrdf = svbrdf.center_crop(res)
        return svbrdf, str(path)
    source = registry.build("material", cfg.material)
    return source(0, res), f"{cfg.material.name} material (seed {cfg.material.get('seed')})"
