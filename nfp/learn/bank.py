"""A material bank: procedural materials generated once, cached on disk, cropped at will.

Generating a 256-px procedural material costs about 0.14 s of one core, more than the
training step it feeds at 64 px. A bank generates ``count`` materials of a source once
(seeded: material ``i`` of the bank is material ``i`` of the source), stores them as one
float16 ``.npy`` file of network-space maps ``(count, 10, size, size)`` and memory-maps
it, so every training sample only crops, augments and renders.

The file's name is a hash of the source spec, the size, the count and the generator's
source code (``plugins/material/*.py`` and :mod:`nfp.physics.textures`): changing any of them
builds a new bank instead of reusing a stale one. Files appear whole or not at all
(written to a temporary name, then renamed).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from nfp import plugins, registry
from nfp._resources import PACKAGE_DIR, PLUGINS_DIR
from nfp.errors import ConfigError
from nfp.io import atomic_write
from nfp.physics.svbrdf import SVBRDF

log = logging.getLogger("nfp.learn.bank")
# The code a bank's content depends on besides its spec.
GENERATOR_FILES = (PACKAGE_DIR / "physics" / "textures.py",
                   *sorted((PLUGINS_DIR / "material").glob("*.py")))
CHUNK = 16  # materials per worker task


def default_dir() -> Path:
    """``$NFP_CACHE/banks``, else ``~/.cache/nfp/banks``."""
    return Path(os.environ.get("NFP_CACHE", Path.home() / ".cache" / "nfp")) / "banks"


def bank_key(spec: dict[str, Any], size: int, count: int) -> str:
    """A hash of what the bank's content depends on (spec, size, count, generator code)."""
    h = hashlib.sha256(json.dumps({"spec": spec, "size": size, "count": count},
                                  sort_keys=True).encode())
    for f in GENERATOR_FILES:
        if f.is_file():
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _generate(spec: dict[str, Any], size: int, start: int, stop: int) -> np.ndarray:
    """Materials ``start .. stop-1`` of ``spec`` as network-space float16 ``(n, 10, S, S)``."""
    torch.set_num_threads(1)  # one process per core
    plugins.discover()
    material = registry.build("material", spec)
    return np.stack([material(i, size).to_network()[0].numpy() for i in range(start, stop)]
                    ).astype(np.float16)


class MaterialBank:
    """``count`` materials of a ``material`` plugin spec at ``size`` px, from disk.

    Args:
        spec: the material plugin config (``name``, ``seed``, ...).
        workers: processes that build a missing bank (0: in this process).
        folder: where banks live (default :func:`default_dir`).
    """

    def __init__(self, spec: dict[str, Any], size: int, count: int, workers: int = 2,
                 folder: str | Path | None = None) -> None:
        if count < 1 or size < 1:
            raise ConfigError(f"a material bank needs count >= 1 and size >= 1, got count="
                              f"{count}, size={size}")
        self.spec, self.size, self.count = dict(spec), int(size), int(count)
        self.path = Path(folder or default_dir()) / (
            f"{spec.get('name')}-{size}px-{count}-{bank_key(self.spec, size, count)}.npy")
        if not self.path.is_file():
            self._build(workers)
        self.maps = np.load(self.path, mmap_mode="r")
        if self.maps.shape != (count, 10, size, size):
            raise ConfigError(f"{self.path}: holds {self.maps.shape}, expected "
                              f"{(count, 10, size, size)}; delete it to rebuild")

    def _build(self, workers: int) -> None:
        log.info("building material bank %s (%d materials at %d px, once)", self.path,
                 self.count, self.size)
        self._name_earlier_banks()
        chunks = [(s, min(s + CHUNK, self.count)) for s in range(0, self.count, CHUNK)]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(self.path) as tmp:
            out = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.float16,
                                            shape=(self.count, 10, self.size, self.size))
            bar = tqdm(total=self.count, desc="material bank", unit="material")
            if workers > 0:
                with ProcessPoolExecutor(workers) as pool:
                    futures = [(s, pool.submit(_generate, self.spec, self.size, s, e))
                               for s, e in chunks]
                    for s, fut in futures:
                        part = fut.result()
                        out[s : s + len(part)] = part
                        bar.update(len(part))
            else:
                for s, e in chunks:
                    out[s:e] = _generate(self.spec, self.size, s, e)
                    bar.update(e - s)
            bar.close()
            out.flush()
            del out

    def _name_earlier_banks(self) -> None:
        """Warn of the folder's other banks: each is gigabytes, and a change of the
        generator's code leaves the earlier ones unused (the cache never deletes a file
        another run may be reading)."""
        others = sorted(p for p in self.path.parent.glob("*.npy") if p != self.path)
        if others:
            gib = sum(p.stat().st_size for p in others) / 2**30
            log.warning("%d other material bank(s) in %s hold %.1f GiB (%s): delete those no "
                        "run uses", len(others), self.path.parent, gib,
                        ", ".join(p.name for p in others))

    def __len__(self) -> int:
        return self.count

    def get(self, index: int, top: int = 0, left: int = 0, resolution: int | None = None
            ) -> SVBRDF:
        """Material ``index`` (mod the count), its ``resolution`` window at (top, left)."""
        res = self.size if resolution is None else resolution
        part = self.maps[index % self.count, :, top : top + res, left : left + res]
        return SVBRDF.from_network(torch.from_numpy(np.array(part, dtype=np.float32))[None])
