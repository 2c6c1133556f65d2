"""The procedural material source (plugins/material/procedural.py) and nfp.physics.textures."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import pytest
import torch
from kornia.filters import gaussian_blur2d
from omegaconf import OmegaConf

from nfp.errors import ConfigError
from nfp.physics import textures as tx
from nfp.plugins import builtin_config_dir, discover
from nfp.registry import build, get

discover()
Procedural = get("material", "procedural")
KINDS: tuple[str, ...] = sys.modules[Procedural.__module__].KINDS
RES = 64  # small maps keep the suite fast; structure is resolution independent


def _corr(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(torch.corrcoef(torch.stack([a.flatten(), b.flatten()]))[0, 1])


# ---- the source ---------------------------------------------------------------------
def test_deterministic_per_seed_and_index() -> None:
    a, b = Procedural(seed=3)(5, RES), Procedural(seed=3)(5, RES)
    for name, t in a.maps().items():
        assert torch.equal(t, b.maps()[name]), name
    assert not torch.equal(a.d, Procedural(seed=3)(6, RES).d)
    assert not torch.equal(a.d, Procedural(seed=4)(5, RES).d)


@pytest.mark.parametrize("index", range(24))
def test_materials_are_valid(index: int) -> None:
    m = Procedural(seed=1)(index, RES)
    assert m.shape == (1, RES, RES)
    m.validate()
    for t in (m.n, m.d, m.r, m.s):
        assert torch.isfinite(t).all()
    assert float(m.n[:, 2].min()) > 0
    assert float(m.r.min()) >= 0.08 and float(m.r.max()) <= 0.95
    assert 0.1 <= float(m.r.median()) <= 0.9
    assert float(m.r.std()) > 0.005  # roughness varies spatially


def test_resolution_argument() -> None:
    src = Procedural()
    for res in (32, 100):
        m = src(0, res)
        assert tuple(m.n.shape) == (1, 3, res, res)
        assert tuple(m.r.shape) == (1, 1, res, res)
    with pytest.raises(ConfigError):
        src(0, 1)


def test_same_material_at_every_resolution() -> None:
    # The 2N - 1 grid contains the N grid (end points included), so every other pixel of
    # the fine map samples the same world point; only antialiasing widths differ.
    src = Procedural(seed=2)
    for index in range(6):
        coarse, fine = src(index, 65), src(index, 129)
        assert float((coarse.d - fine.d[..., ::2, ::2]).abs().mean()) < 0.015, index
        assert float((coarse.r - fine.r[..., ::2, ::2]).abs().mean()) < 0.02, index


@pytest.mark.parametrize("kind", KINDS)
def test_each_kind_selectable(kind: str) -> None:
    src = Procedural(kinds=[kind])
    for index in range(3):
        assert src.describe(index)[0] == kind
        src(index, RES)


def test_unknown_kind_lists_known_kinds() -> None:
    with pytest.raises(ConfigError) as err:
        Procedural(kinds=["tiles", "plush"])
    message = str(err.value)
    assert "plush" in message
    assert all(k in message for k in KINDS)
    with pytest.raises(ConfigError):
        Procedural(kinds=[])
    with pytest.raises(ConfigError):
        Procedural(metallic_fraction=1.5)


def test_metallic_and_dielectric() -> None:
    src = Procedural(seed=0)
    flags = {True: 0, False: 0}
    for index in range(40):
        kind, metallic = src.describe(index)
        m = src(index, 32)
        flags[metallic] += 1
        if metallic:
            assert float(m.s.mean()) > 0.3 and float(m.d.mean()) < 0.1, (index, kind)
        else:
            assert float(m.s.max()) < 0.1, (index, kind)
            assert float(m.s.std(dim=1).max()) < 1e-6  # dielectric F0 is grey
    assert flags[True] >= 4 and flags[False] >= 4, flags


def test_metallic_fraction_and_forced_kinds() -> None:
    assert not any(Procedural(metallic_fraction=0.0).describe(i)[1] for i in range(20))
    assert all(Procedural(metallic_fraction=1.0).describe(i)[1] for i in range(20))
    # A kind decides when the drawn choice does not fit it.
    assert all(Procedural(kinds=["metal_dented"], metallic_fraction=0.0).describe(i)[1]
               for i in range(10))
    assert not any(Procedural(kinds=["bricks"], metallic_fraction=1.0).describe(i)[1]
                   for i in range(10))


@pytest.mark.parametrize("kind", ["tiles", "bricks", "flagstone", "leather"])
def test_roughness_follows_the_structure(kind: str) -> None:
    # Joints and creases are recessed and rougher: roughness anticorrelates with height.
    src = Procedural(seed=5, kinds=[kind], metallic_fraction=0.0)
    for index in range(4):
        m, height = src.with_height(index, 128)
        assert _corr(m.r, height) < -0.2, index


def test_config_builds_the_source() -> None:
    cfg = OmegaConf.load(Path(builtin_config_dir()) / "material" / "procedural.yaml")
    assert cfg.name == "procedural" and cfg.kinds is None
    src = build("material", OmegaConf.to_container(cfg))
    assert isinstance(src, Procedural)
    assert src.kinds == list(KINDS) and src.metallic_fraction == 0.3


# ---- texture primitives -------------------------------------------------------------
def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def test_height_to_normal_orientation() -> None:
    # A dome: normals lean right on the right, up (+y) at the top row, z > 0.
    x, y = tx.grid(33)
    n = tx.height_to_normal(0.1 * (1 - x**2 - y**2))
    assert n.shape == (3, 33, 33)
    assert float(n[0, 16, 30]) > 0.1 and float(n[0, 16, 2]) < -0.1
    assert float(n[1, 2, 16]) > 0.1 and float(n[1, 30, 16]) < -0.1
    assert torch.allclose(n.norm(dim=0), torch.ones(33, 33))
    # Slope 0.5 along x: n ~ (-0.5, 0, 1), and strength scales the slope.
    ramp = tx.height_to_normal(0.5 * x, strength=2.0)
    assert torch.allclose(ramp[:, 16, 16], torch.tensor([-1.0, 0.0, 1.0]) / math.sqrt(2))


@pytest.mark.parametrize("noise", [tx.gradient_noise, tx.value_noise])
def test_noise_is_seeded_and_resolution_independent(noise) -> None:
    xc, yc = tx.grid(33)
    xf, yf = tx.grid(65)
    coarse = tx.fbm(xc, yc, 4, _gen(), 4, basis=noise)
    fine = tx.fbm(xf, yf, 4, _gen(), 4, basis=noise)
    assert torch.allclose(coarse, fine[::2, ::2], atol=1e-5)
    assert float(coarse.abs().max()) <= 1.0 + 1e-4 and float(coarse.std()) > 0.05
    assert not torch.equal(coarse, tx.fbm(xc, yc, 4, _gen(1), 4, basis=noise))


def test_voronoi_edges_and_ids() -> None:
    x, y = tx.grid(96)
    cells = tx.voronoi(x, y, 6, _gen())
    assert cells.ids.min() >= 0 and cells.ids.max() < cells.count
    assert float(cells.edge.min()) >= 0 and float(cells.f1.max()) < 2 * cells.size
    # Where neighbouring pixels belong to different cells, the border is within a pixel.
    step = 2 / 95
    border = cells.ids[:, 1:] != cells.ids[:, :-1]
    assert border.any()
    assert float(cells.edge[:, 1:][border].max()) <= step


def test_tile_layout_joints() -> None:
    x, y = tx.grid(128)
    lay = tx.tile_layout(x, y, 4, 2, _gen(), joint=0.05, row_offset=0.5)
    assert lay.count == 8 and lay.ids.max() < 8
    # Tile centres are inside, the joint between rows (y = 0.5) is not.
    assert float(lay.inside.max()) == pytest.approx(0.225, abs=0.01)
    row = round((1 - 0.5) / 2 * 127)
    assert float(lay.inside[row].max()) < 0.01


def test_fine_relief_kinds_are_opt_in_and_bumpy():
    extra = sys.modules[Procedural.__module__].EXTRA_KINDS
    default = build("material", {"name": "procedural", "seed": 0})
    assert not {default.describe(i)[0] for i in range(200)} & set(extra)
    for kind in ("fabric", "pitted"):
        assert kind in extra
        m = build("material", {"name": "procedural", "seed": 1, "kinds": [kind]})
        tilt = sum(float(torch.rad2deg(torch.acos(m(i, 128).n[:, 2].clamp(-1, 1))).mean())
                   for i in range(6)) / 6
        assert 3 < tilt < 25, kind  # fine relief: visible, not a spiky field


def test_plain_kind_is_nearly_uniform_from_mirror_smooth_to_matte():
    m = build("material", {"name": "procedural", "seed": 2, "kinds": ["plain"],
                           "metallic_fraction": 0.5})
    roughness, metallic = [], []
    for i in range(16):
        x = m(i, 128)
        assert float(torch.rad2deg(torch.acos(x.n[:, 2].clamp(-1, 1))).max()) < 2.0
        for t in (x.d, x.r, x.s):  # relative variation of a few percent at most
            assert float((t.std((2, 3)) / t.mean((2, 3))).max()) < 0.1
        roughness.append(float(x.r.mean()))
        metallic.append(m.describe(i)[1])
    assert min(roughness) < 0.15 and max(roughness) > 0.4
    assert any(metallic) and not all(metallic)


def low_band_relief(m: Any, sigma: float) -> float:
    """RMS of the normals' x, y after a Gaussian blur of ``sigma`` px, about their mean:
    how much of the relief lies at scales of several pixels."""
    n = gaussian_blur2d(m.n[:, :2], (int(6 * sigma) | 1,) * 2, (sigma, sigma),
                        border_type="reflect")
    return float((n - n.mean((2, 3), keepdim=True)).pow(2).mean().sqrt())


def test_cobbles_and_cushions_have_the_broad_relief_the_other_kinds_lack():
    """The Deschaintre files' stone and leather mixes have a low-band relief of about 0.11
    (sigma 4 px at 256 px; the 32 training files); leather and stone here about 0.01-0.04.
    The two opt-in kinds bring that scale, and stay valid materials."""
    extra = sys.modules[Procedural.__module__].EXTRA_KINDS
    relief = {}
    for kind in ("cobbles", "cushions", "leather", "stone"):
        src = build("material", {"name": "procedural", "seed": 3, "kinds": [kind],
                                 "metallic_fraction": 0.3})
        maps = [src(i, 128).validate(kind) for i in range(4)]
        assert all(src.describe(i)[0] == kind for i in range(4))
        relief[kind] = sum(low_band_relief(m, 2.0) for m in maps) / 4
    assert {"cobbles", "cushions"} <= set(extra)
    assert min(relief["cobbles"], relief["cushions"]) > 0.07 > 0.05 > max(
        relief["leather"], relief["stone"]), relief
