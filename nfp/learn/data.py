"""Training and evaluation data: materials rendered into capture pairs on the fly.

Every sample is a pure function of (set seed, sample index): the index seeds its own
``torch.Generator``, which picks the material, its crop and augmentation, and the
hand-held noise. So DataLoader workers never duplicate samples, a resumed run sees the
same data order, and validation/test sets are fixed.

Training and validation crops (``data.resolution``, e.g. 64 px) are rendered as windows
of a ``data.sample_size`` sample (the test resolution, 256 px): each pixel keeps the
light and view geometry of its place in the whole sample, and procedural materials are
generated at the sample size, so crops see the test's highlight falloff and texture
scale. Every sample carries its window as ``crop`` = (top, left, size, size). Test sets
are whole samples.

Input modes (Sec. 5.2.1): ``near_far`` (the method), ``near_near`` and ``far_far``. In
the two single-distance modes the second image is taken from the same height with the
co-located flash/camera moved sideways to (``second_offset``, 0, h) (default 0.5, a
quarter of the sample width), so the pair still differs in lighting.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf
from torch import Tensor
from torch.utils.data import DataLoader, Dataset, Sampler

from nfp import plugins, registry
from nfp.errors import ConfigError, InputError, check_choice
from nfp.io import load_deschaintre
from nfp.learn.bank import MaterialBank
from nfp.physics.noise import MIN_HEIGHT
from nfp.physics.render import colocated
from nfp.physics.svbrdf import SVBRDF

INPUT_MODES = ("near_far", "near_near", "far_far")
IMAGE_SUFFIXES = (".png",)


# ---- augmentation (consistent over all maps; normals rotate with the image) ------------
def flip_x(m: SVBRDF) -> SVBRDF:
    """Mirror left-right: x -> -x, so n_x changes sign."""
    n = m.n.flip(-1) * torch.tensor([-1.0, 1, 1], dtype=m.dtype).view(1, 3, 1, 1)
    return SVBRDF(n, m.d.flip(-1), m.r.flip(-1), m.s.flip(-1))


def flip_y(m: SVBRDF) -> SVBRDF:
    """Mirror top-bottom: y -> -y, so n_y changes sign."""
    n = m.n.flip(-2) * torch.tensor([1.0, -1, 1], dtype=m.dtype).view(1, 3, 1, 1)
    return SVBRDF(n, m.d.flip(-2), m.r.flip(-2), m.s.flip(-2))


def rot90(m: SVBRDF, k: int = 1) -> SVBRDF:
    """Rotate by k quarter turns counter-clockwise (as displayed); (n_x, n_y) turn too."""
    k %= 4
    rot = [t.rot90(k, dims=(-2, -1)) for t in (m.n, m.d, m.r, m.s)]
    n = rot[0]
    for _ in range(k):  # CCW quarter turn with y up: (x, y) -> (-y, x)
        n = torch.stack([-n[:, 1], n[:, 0], n[:, 2]], dim=1)
    return SVBRDF(n, *rot[1:])


def augment(m: SVBRDF, gen: torch.Generator) -> SVBRDF:
    """A random element of the 8 symmetries of the square."""
    draws = torch.randint(0, 2, (2,), generator=gen).tolist()
    k = int(torch.randint(0, 4, (1,), generator=gen))
    if draws[0]:
        m = flip_x(m)
    if draws[1]:
        m = flip_y(m)
    return rot90(m, k)


# ---- material sources ----------------------------------------------------------------
# Each part as the pieces it holds: train = fit + val, so a run can validate on files of
# the folder it does not fit (part: fit in sources, part: val in val_sources).
FOLDER_PARTS = {"all": {"fit", "val", "test"}, "train": {"fit", "val"}, "test": {"test"},
                "fit": {"fit"}, "val": {"val"}}


def every_nth(files: list[Path], n: int) -> tuple[list[Path], list[Path]]:
    """``(the rest, every n-th file)``: the last of each group of ``n`` is held out."""
    held = [i % n == n - 1 for i in range(len(files))]
    return ([f for f, h in zip(files, held, strict=True) if not h],
            [f for f, h in zip(files, held, strict=True) if h])


def split_files(files: list[Path], part: str, test_every: int) -> list[Path]:
    """A fixed split of sorted files: every ``test_every``-th file is held out for testing
    (``test``), so a model never trains on its test materials; the others are ``train``,
    itself split the same way into ``fit`` and every ``test_every``-th, ``val``."""
    check_choice("a folder source's part", part, tuple(FOLDER_PARTS))
    if part != "all" and int(test_every) < 2:
        raise ConfigError(f"test_every must be >= 2 to split a folder, got {test_every}")
    if part == "all":
        return list(files)
    train, test = every_nth(list(files), int(test_every))
    fit, val = every_nth(train, int(test_every))
    return {"train": train, "test": test, "fit": fit, "val": val}[part]


class FolderSource:
    """Deschaintre-format five-panel PNGs of a folder (random crops, or centre crops)."""

    def __init__(self, root: str | Path, albedo_gamma: float = 1.0, part: str = "all",
                 test_every: int = 4) -> None:
        self.root = Path(root).expanduser()
        if not self.root.is_dir():
            raise InputError(self.root, "data folder not found")
        files = sorted(p for p in self.root.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise InputError(self.root, "holds no .png material files")
        self.files = split_files(files, part, test_every)
        if not self.files:
            raise InputError(self.root, f"holds no files for part={part} "
                                        f"(test_every={test_every}, {len(files)} files)")
        self.albedo_gamma = albedo_gamma
        self._cache: dict[Path, SVBRDF] = {}

    def __len__(self) -> int:
        return len(self.files)

    def describe(self, index: int) -> str:
        return self.files[index % len(self.files)].name

    def get(self, index: int, resolution: int, gen: torch.Generator | None,
            window: tuple[int, int, int] | None = None) -> SVBRDF:
        """Material ``index`` (mod the file count): a random crop when ``gen`` is given,
        the centre crop (the test protocol) otherwise. The files are stationary textures
        at the test's pixel scale, so where the crop sits in its sample (``window``) does
        not change which part of the file is taken."""
        path = self.files[index % len(self.files)]
        if path not in self._cache:  # decoding a PNG costs more than the crop it gives
            self._cache[path] = load_deschaintre(path, self.albedo_gamma)
        m = self._cache[path]
        h, w = m.resolution
        if min(h, w) < resolution:
            raise InputError(self.files[index % len(self.files)],
                             f"maps are {w}x{h}, smaller than the resolution {resolution}")
        if gen is None:
            return m.center_crop(resolution)
        top = int(torch.randint(0, h - resolution + 1, (1,), generator=gen))
        left = int(torch.randint(0, w - resolution + 1, (1,), generator=gen))
        return m.crop(top, left, resolution)


class ProceduralSource:
    """A ``material`` plugin as a source (its index is the sample index).

    Args:
        spec: the material plugin config.
        bank: > 0: serve materials of ``bank_size`` px from a :class:`~nfp.learn.bank.MaterialBank`
            of this many materials (index ``i`` is material ``i mod bank``), generated once.
    """

    def __init__(self, spec: dict[str, Any], bank: int = 0, bank_size: int = 0,
                 bank_workers: int = 2) -> None:
        plugins.discover()
        self.material = registry.build("material", spec)
        self.label = f"{spec.get('name')} (seed {spec.get('seed')})"
        self.bank = MaterialBank(spec, bank_size, bank, bank_workers) if bank > 0 else None

    def describe(self, index: int) -> str:
        if self.bank is not None:  # the bank repeats its materials
            return f"{self.label} #{index % len(self.bank)} (bank)"
        return f"{self.label} #{index}"

    def get(self, index: int, resolution: int, gen: torch.Generator | None,
            window: tuple[int, int, int] | None = None) -> SVBRDF:
        """Material ``index``; with ``window`` = (top, left, size), its crop at (top, left)
        of the material generated at ``size`` (the texture scale of a whole sample)."""
        top, left, size = window if window is not None else (0, 0, resolution)
        if self.bank is not None and size == self.bank.size:
            return self.bank.get(index, top, left, resolution)
        if size == resolution:
            return self.material(index, resolution)
        return self.material(index, size).crop(top, left, resolution)


def build_source(spec: dict[str, Any], albedo_gamma: float, bank: int = 0, bank_size: int = 0,
                 bank_workers: int = 2) -> ProceduralSource | FolderSource:
    """A data source from its config; ``bank`` > 0 banks a procedural source
    (:class:`ProceduralSource`)."""
    spec = dict(spec)
    kind = spec.pop("kind", None)
    spec.pop("weight", None)
    if kind == "folder":
        if not spec.get("root"):
            raise ConfigError("a folder data source needs 'root' (data.root=DIR)")
        return FolderSource(spec["root"], albedo_gamma, spec.get("part", "all"),
                            int(spec.get("test_every", 4)))
    if kind == "material":
        return ProceduralSource(spec, bank, bank_size, bank_workers)
    raise ConfigError(f"data source kind must be 'material' or 'folder', got '{kind}'")


# ---- samples -------------------------------------------------------------------------
@dataclass
class SampleSpec:
    """How a material becomes a training sample."""

    near: float
    far: float
    lamp_intensity: float
    gamma: float
    inputs: str = "near_far"
    second_offset: float = 0.5
    quantize_bits: int = 8  # 0 keeps float captures

    def positions(self) -> tuple[Sequence[float], Sequence[float]]:
        """Ideal positions of the two shots for the input mode."""
        check_choice("data.inputs", self.inputs, INPUT_MODES)
        h1, h2 = {"near_far": (self.near, self.far), "near_near": (self.near, self.near),
                  "far_far": (self.far, self.far)}[self.inputs]
        second_x = 0.0 if self.inputs == "near_far" else self.second_offset
        return (0.0, 0.0, h1), (second_x, 0.0, h2)

    def capture(self, m: SVBRDF, position: Sequence[float] | Tensor, crop: Tensor) -> Tensor:
        """The 8-bit (``quantize_bits``) co-located capture ``(3, H, W)`` of ``m``
        ``(1, C, H, W)`` from ``position`` ``(3,)``; ``crop`` ``(1, 4)`` places the maps."""
        linear = colocated(m, position, self.lamp_intensity, crop)
        return quantize(linear, self.gamma, self.quantize_bits)[0]


def quantize(linear: Tensor, gamma: float, bits: int) -> Tensor:
    """Clip, gamma-encode, round to ``bits`` and decode back: an LDR camera file."""
    x = linear.clamp(0, 1)
    if bits <= 0:
        return x
    levels = 2**bits - 1
    return (torch.round(x ** (1 / gamma) * levels) / levels) ** gamma


def make_sample(m: SVBRDF, spec: SampleSpec, noise: Any, gen: torch.Generator,
                crop: Tensor | None = None) -> dict[str, Tensor]:
    """Ideal and hand-held captures of one material ``(1, C, H, W)``, batch dim dropped.

    Args:
        crop: ``(1, 4)`` window (top, left, full_h, full_w) of the maps in their sample;
            ``None``: the maps are the whole sample.
    """
    h, w = m.resolution
    crop = torch.tensor([[0, 0, h, w]]) if crop is None else crop
    p1, p2 = spec.positions()
    noisy = noise(m, p1, p2, spec.lamp_intensity, gen, crop)
    q = [quantize(t, spec.gamma, spec.quantize_bits)[0] for t in (noisy.near, noisy.far)]
    return {"maps": m.to_network()[0], "near": spec.capture(m, p1, crop),
            "far": spec.capture(m, p2, crop), "noisy_near": q[0], "noisy_far": q[1],
            "crop": crop[0],
            "noisy_positions": torch.cat([noisy.near_position, noisy.far_position]).float()}


class MaterialDataset(Dataset):
    """Samples ``0 .. length-1`` of a weighted mix of material sources.

    Args:
        sources: material sources and their weights.
        fixed: evaluation set (centre crops, no augmentation, source picked by index).
        sample_size: the samples' size; a smaller ``resolution`` makes each sample a
            window of it (random for training, central for fixed sets). 0: whole samples.
    """

    def __init__(self, sources: list[tuple[Any, float]], spec: SampleSpec, noise: Any,
                 resolution: int, seed: int, length: int, fixed: bool = False,
                 sample_size: int = 0, clean_fraction: float = 0.0,
                 curriculum: list[tuple[int, int]] | None = None,
                 clean_far_std: float = 0.0) -> None:
        if not sources:
            raise ConfigError("data.sources is empty")
        self.sources, self.spec, self.noise = sources, spec, noise
        self.resolution, self.seed, self.length, self.fixed = resolution, seed, length, fixed
        if not 0.0 <= clean_fraction <= 1.0:
            raise ConfigError(f"data.clean_fraction must be in [0, 1], got {clean_fraction}")
        self.clean_fraction = clean_fraction
        if clean_far_std < 0:
            raise ConfigError(f"data.clean_far_std must be >= 0, got {clean_far_std}")
        self.clean_far_std = clean_far_std
        # (first sample index, crop size) pairs, ascending; the first starts at 0.
        self.curriculum = sorted(curriculum or [(0, resolution)])
        sizes = [size for _, size in self.curriculum]
        if 0 < sample_size < max(sizes):
            raise ConfigError(f"data.sample_size={sample_size} is smaller than the crops "
                              f"({max(sizes)} px)")
        self.sample_size = max(sample_size, *sizes)
        weights = torch.tensor([w for _, w in sources], dtype=torch.float64)
        if (weights < 0).any() or weights.sum() <= 0:
            raise ConfigError(f"data source weights must be >= 0 and not all 0, got "
                              f"{weights.tolist()}")
        self.weights = weights / weights.sum()

    def __len__(self) -> int:
        return self.length

    def _pick(self, index: int) -> tuple[Any, torch.Generator]:
        """The source of sample ``index`` and the generator that continues its draws."""
        gen = torch.Generator().manual_seed(self.seed * 1_000_003 + index)
        pick = int(torch.multinomial(self.weights, 1, generator=gen))
        return self.sources[pick][0], gen

    def describe(self, index: int) -> str:
        return self._pick(index)[0].describe(index)

    def crop_size(self, index: int) -> int:
        """The crop size of sample ``index`` under the curriculum."""
        return [size for start, size in self.curriculum if start <= index][-1]

    def __getitem__(self, index: int) -> dict[str, Tensor]:
        source, gen = self._pick(index)
        res, size = self.crop_size(index), self.sample_size
        if self.fixed:
            top = left = (size - res) // 2
        else:
            top, left = (int(torch.randint(0, size - res + 1, (1,), generator=gen))
                         for _ in range(2))
        m = source.get(index, res, None if self.fixed else gen, (top, left, size))
        if not self.fixed:
            m = augment(m, gen)
        crop = torch.tensor([[top, left, size, size]])
        sample = make_sample(m, self.spec, self.noise, gen, crop)
        # Clean captures among the "noisy" ones teach the denoiser to leave them clean
        # (drawn only when asked for, so earlier runs keep their random streams).
        clean = (self.clean_fraction > 0
                 and float(torch.rand(1, generator=gen)) < self.clean_fraction)
        if clean:
            sample["noisy_near"], sample["noisy_far"] = sample["near"], sample["far"]
            sample["noisy_positions"] = torch.tensor(self.spec.positions())
            if self.clean_far_std > 0:  # the far shot's height stays hand-held
                sample["noisy_far"], sample["noisy_positions"][1] = self._far_from_height(
                    m, crop, gen)
                clean = False
        sample["clean"] = torch.tensor(float(clean))  # 1: the "noisy" captures are the clean ones
        sample["index"] = torch.tensor(index)
        return sample

    def _far_from_height(self, m: SVBRDF, crop: Tensor, gen: torch.Generator
                         ) -> tuple[Tensor, Tensor]:
        """The second capture ``(3, H, W)`` of ``m`` from its ideal position but at a height
        drawn N(h_F, ``clean_far_std``) (floored at :data:`MIN_HEIGHT` h_F), and that
        position ``(3,)``."""
        pos = torch.tensor(self.spec.positions()[1])
        h_f = float(pos[2])
        pos[2] = max(h_f + self.clean_far_std * float(torch.randn(1, generator=gen)),
                     MIN_HEIGHT * h_f)
        return self.spec.capture(m, pos, crop), pos


class OffsetSampler(Sampler[int]):
    """Indices ``start .. length-1`` in order: training data continues where a resumed
    run stopped.

    Its length is the whole run's, ``length``: Lightning restores a resumed epoch's count
    of done batches and ends the epoch when the count reaches the loader's length, so a
    length without the done samples ended it early and replayed them in a second epoch.
    """

    def __init__(self, length: int, start: int = 0) -> None:
        self.length, self.start = length, start

    def __iter__(self):
        return iter(range(self.start, self.length))

    def __len__(self) -> int:
        return self.length


def _worker_init(_: int) -> None:
    # Samples carry their own generators; one thread per worker avoids oversubscription.
    torch.set_num_threads(1)


def sample_spec(cfg: DictConfig) -> SampleSpec:
    c, d = cfg.capture, cfg.data
    return SampleSpec(c.near, c.far, c.lamp_intensity, c.gamma, d.inputs, d.second_offset,
                      d.quantize_bits)


def check_val_apart(val: list[dict[str, Any]], test: list[dict[str, Any]]) -> None:
    """Refuse validation sources that share materials with test sources: a material
    plugin with the same name, seed and kinds, or a folder whose parts overlap (``all``
    overlaps every part). Weights and sizes do not matter."""
    def overlap(a: dict[str, Any], b: dict[str, Any]) -> bool:
        if a.get("kind") != b.get("kind"):
            return False
        if a.get("kind") == "folder":
            pieces = FOLDER_PARTS[a.get("part", "all")] & FOLDER_PARTS[b.get("part", "all")]
            return (Path(str(a.get("root"))).expanduser().resolve()
                    == Path(str(b.get("root"))).expanduser().resolve() and bool(pieces))
        return all(a.get(k) == b.get(k) for k in ("name", "seed", "kinds"))

    shared = [v for v in val if any(overlap(v, t) for t in test)]
    if shared:
        raise ConfigError(f"data.val_sources repeats a test source ({shared[0]}): "
                          "checkpoints would be chosen on the test materials; give "
                          "validation other materials (another seed, another folder part)")


def dataset(cfg: DictConfig, split: str, resolution: int, length: int | None = None
            ) -> MaterialDataset:
    """The ``train``, ``val`` or ``test`` set of a run config at ``resolution``.

    Training draws from ``data.sources`` (random crops, augmentation); validation and test
    are fixed sets (centre crops) of ``data.val_sources`` and ``data.eval_sources``, of
    ``data.val_size`` and ``data.test_size`` materials (``null``: every file of the first
    folder source). Training and validation samples are windows of ``data.sample_size``
    samples; test samples are whole.

    Raises:
        ConfigError: a validation source that is also a test source (checkpoints would be
            chosen on the test materials).
    """
    plugins.discover()
    d = cfg.data
    key = {"train": "sources", "val": "val_sources", "test": "eval_sources"}[split]
    if split == "val":
        check_val_apart(OmegaConf.to_container(d.val_sources, resolve=True),
                        OmegaConf.to_container(d.eval_sources, resolve=True))
    # Only training banks its procedural sources: evaluation sets are small and fixed.
    bank = int(d.get("bank") or 0) if split == "train" else 0
    bank_size = int(d.get("sample_size") or resolution)
    sources = [(build_source(s, float(cfg.albedo_gamma), bank, bank_size,
                             int(d.get("bank_workers", 2))), float(s.get("weight", 1.0)))
               for s in OmegaConf.to_container(d[key], resolve=True)]
    seed = {"train": d.seed, "val": d.val_seed, "test": d.test_seed}[split]
    if length is None:
        name = "val_size" if split == "val" else "test_size"
        size = d.get(name)
        if not size and not hasattr(sources[0][0], "__len__"):
            raise ConfigError(f"data.{name} is null, which means 'every file', but the first "
                              f"of data.{key} is an endless material source: set "
                              f"data.{name}=N")
        length = int(size) if size else len(sources[0][0])
    sample_size = 0 if split == "test" else int(d.get("sample_size") or 0)
    train = split == "train"
    return MaterialDataset(sources, sample_spec(cfg), registry.build("noise", cfg.noise),
                           resolution, int(seed), length, fixed=not train,
                           sample_size=sample_size,
                           clean_fraction=float(d.get("clean_fraction") or 0) if train else 0.0,
                           clean_far_std=float(d.get("clean_far_std") or 0) if train else 0.0,
                           curriculum=curriculum(d.get("curriculum"), resolution, length,
                                                 int(d.batch_size)) if train else None)


def curriculum(spec: Any, resolution: int, length: int, batch_size: int
               ) -> list[tuple[int, int]]:
    """``data.curriculum`` ``[[fraction of training, crop px], ...]`` (e.g. ``[[0.7, 128]]``)
    as (first sample index, crop px) pairs; starts are whole batches, so a batch has one
    size."""
    steps = max(1, length // max(1, batch_size))
    out = [(0, resolution)]
    try:
        pairs = sorted((float(f), int(v)) for f, v in list(spec or []))
    except (TypeError, ValueError):
        raise ConfigError(f"data.curriculum must be [[fraction, crop px], ...], got {spec}"
                          ) from None
    for frac, size in pairs:
        if not 0.0 <= frac < 1.0 or size < 1:
            raise ConfigError(f"data.curriculum maps fractions in [0, 1) to crop sizes, got "
                              f"[{frac}, {size}]")
        out.append((round(frac * steps) * batch_size, size))
    return out


class NfpDataModule(L.LightningDataModule):
    """Train / validation / test loaders from the ``data`` and ``capture`` configs."""

    def __init__(self, cfg: DictConfig, total_steps: int) -> None:
        super().__init__()
        self.cfg, self.total_steps = cfg, total_steps
        d = cfg.data
        self.batch_size, self.workers = int(d.batch_size), int(d.num_workers)
        res = int(d.resolution)
        self.train_set = dataset(cfg, "train", res, self.total_steps * self.batch_size)
        self.val_set = dataset(cfg, "val", res)
        self.test_set = dataset(cfg, "test", res)

    def _loader(self, ds: Dataset, sampler: Sampler | None = None) -> DataLoader:
        return DataLoader(ds, batch_size=self.batch_size, sampler=sampler,
                          num_workers=self.workers, worker_init_fn=_worker_init,
                          persistent_workers=self.workers > 0)

    def train_dataloader(self) -> DataLoader:
        start = 0
        if self.trainer is not None:
            start = int(self.trainer.global_step) * self.batch_size
        return self._loader(self.train_set, OffsetSampler(len(self.train_set), start))

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.val_set)

    def test_dataloader(self) -> DataLoader:
        return self._loader(self.test_set)
