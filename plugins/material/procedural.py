"""Procedural SVBRDFs: the embedded, infinite default material source.

Each material is built from one shared height/structure field, from which the normal,
albedo, roughness and specular maps all derive, so they are correlated the way real
materials are (mortar is recessed and rougher, with grime along the edges; scratches
are grooves that scatter more; latewood is darker and a little rougher). Heights are in
world units of the sample square, so normals are the height field's true slopes.

Material ``index`` of a source with base ``seed`` is a pure function of (seed, index):
its generator is seeded with ``seed * 1_000_003 + index``, and no draw depends on the
resolution, so the same index at 512 px is the same material at a finer sampling.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from nfp.errors import ConfigError
from nfp.physics import textures as tx
from nfp.physics.svbrdf import SVBRDF
from nfp.registry import register

# Approximate linear F0 of common metals, as in the usual real-time rendering tables.
METALS: dict[str, tuple[float, float, float]] = {
    "gold": (1.00, 0.77, 0.34),
    "copper": (0.95, 0.64, 0.54),
    "brass": (0.91, 0.78, 0.42),
    "silver": (0.97, 0.96, 0.92),
    "aluminium": (0.91, 0.92, 0.92),
    "nickel": (0.66, 0.61, 0.53),
    "iron": (0.56, 0.57, 0.58),
    "chromium": (0.55, 0.56, 0.55),
    "titanium": (0.54, 0.50, 0.45),
}
METAL_DIFFUSE = 0.04  # the small diffuse albedo of a metal (oxide, dirt, subsurface defects)


@dataclass
class _Canvas:
    """The pixel grid a material is drawn on: world coordinates ``(H, W)``, pixel size."""

    x: Tensor
    y: Tensor
    px: float
    gen: torch.Generator


@dataclass
class _Surface:
    """A material before shading: every field derives from one structure.

    Attributes:
        height: ``(H, W)`` world units.
        albedo: ``(3, H, W)`` linear diffuse colour; for metals its luminance modulates F0.
        roughness: ``(H, W)``.
        specular: ``(H, W)`` multiplier of F0 (cavities and joints reflect less).
    """

    height: Tensor
    albedo: Tensor
    roughness: Tensor
    specular: Tensor


def _grey(tone: Tensor) -> Tensor:
    """A grey colour map ``(3, H, W)`` of a tone ``(H, W)``."""
    return tone.expand(3, *tone.shape)


def _tilt(ids: Tensor, count: int, u: Tensor, v: Tensor, gen: torch.Generator,
          slope: float) -> Tensor:
    """A random plane per tile (tiles are never laid perfectly flat), ``(H, W)`` heights."""
    along_x = tx.per_id(ids, count, gen, -slope, slope)
    along_y = tx.per_id(ids, count, gen, -slope, slope)
    return along_x * u + along_y * v


def _jointed(face: _Surface, inside: Tensor, cv: _Canvas, bevel: float, depth: float,
             joint_rough: float) -> _Surface:
    """Lay ``face`` out as tiles/stones separated by recessed, rough mortar joints, with
    grime darkening the faces along their edges.

    Args:
        inside: signed distance to the tile border (positive on the tile), ``(H, W)``.
        bevel: width over which the tile edge rounds off into the joint.
        depth: how far the joint lies below the tile faces.
    """
    top = tx.edge_step(0.0, bevel, inside, cv.px)  # 1 on the faces, 0 in the joint
    sand = tx.fbm(cv.x, cv.y, 96, cv.gen, 2)
    color = tx.palette_color(cv.gen, "mortar", 0.15).view(3, 1, 1) * (1 + 0.12 * sand)
    grime = tx.edge_step(0.0, 3 * bevel, inside, cv.px)  # dirt collects along the edges
    return _Surface(
        height=top * (face.height + depth) + 0.001 * sand,
        albedo=tx.mix(color, face.albedo * (0.8 + 0.2 * grime), top),
        roughness=torch.lerp(joint_rough + 0.04 * sand, face.roughness, top),
        specular=torch.lerp(torch.full_like(top, 0.6), face.specular, top),
    )


# ---- kinds ---------------------------------------------------------------------------
def _tiles(cv: _Canvas) -> _Surface:
    """Square, subway or diagonal ceramic tiles, glazed or matte, in grout."""
    g, (x, y) = cv.gen, (cv.x, cv.y)
    if tx.rand(g) < 0.25:
        x, y = tx.rotate(x, y, math.pi / 4)
    cols = tx.randint(g, 2, 9)
    subway = tx.rand(g) < 0.3
    rows = 2 * cols if subway else cols
    lay = tx.tile_layout(x, y, rows, cols, g, joint=tx.rand(g, 0.008, 0.03),
                         row_offset=0.5 if subway else 0.0, size_jitter=0.002,
                         corner=tx.rand(g, 0.0, 0.02))
    wave = tx.fbm(x, y, 4, g, 3)
    mottle = tx.fbm(x, y, 12, g, 4)
    firing = tx.per_id(lay.ids, lay.count, g, 0.85, 1.15)  # kiln variation per tile
    glazed = tx.rand(g) < 0.65
    r_face = tx.rand(g, 0.1, 0.3) if glazed else tx.rand(g, 0.45, 0.7)
    face = _Surface(
        height=_tilt(lay.ids, lay.count, lay.u, lay.v, g, 0.03) + 0.002 * wave,
        albedo=tx.palette_color(g, "tile", 0.15).view(3, 1, 1) * (firing * (1 + 0.08 * mottle)),
        roughness=r_face * (1 + 0.2 * mottle),
        specular=torch.ones_like(x),
    )
    return _jointed(face, lay.inside, cv, bevel=tx.rand(g, 0.004, 0.015),
                    depth=tx.rand(g, 0.006, 0.02), joint_rough=tx.rand(g, 0.75, 0.9))


def _bricks(cv: _Canvas) -> _Surface:
    """Running-bond bricks with chipped edges, pitted faces and recessed mortar."""
    g, x, y = cv.gen, cv.x, cv.y
    rows = tx.randint(g, 6, 13)
    cols = max(2, round(rows / tx.rand(g, 1.8, 3.2)))
    lay = tx.tile_layout(x, y, rows, cols, g, joint=tx.rand(g, 0.02, 0.045), row_offset=0.5,
                         offset_jitter=0.1, size_jitter=0.006, corner=tx.rand(g, 0.005, 0.02))
    chips = tx.fbm(x, y, 24, g, 4)
    pits = tx.fbm(x, y, 16, g, 5, ridged=True)  # [0, 1], crests = smooth face, 0 = pits
    burn = tx.smoothstep(0.2, 0.8, tx.fbm(x, y, 8, g, 3))
    # Each brick is its own blend of two clay colours and its own brightness.
    clay = tx.mix(tx.palette_color(g, "brick", 0.15), tx.palette_color(g, "brick", 0.15),
                  tx.per_id(lay.ids, lay.count, g) ** 2)
    tone = tx.per_id(lay.ids, lay.count, g, 0.7, 1.2)
    face = _Surface(
        height=_tilt(lay.ids, lay.count, lay.u, lay.v, g, 0.04) + 0.004 * pits,
        albedo=clay * (tone * (0.75 + 0.3 * pits) * (1 - 0.4 * burn)),
        roughness=tx.rand(g, 0.6, 0.75) + 0.1 * (1 - pits),
        specular=0.8 + 0.2 * pits,
    )
    return _jointed(face, lay.inside + 0.012 * chips, cv, bevel=tx.rand(g, 0.01, 0.03),
                    depth=tx.rand(g, 0.015, 0.03), joint_rough=tx.rand(g, 0.85, 0.93))


def _wood(cv: _Canvas) -> _Surface:
    """Wood boards: growth rings of a planar cut through a tilted log, fibres, gaps."""
    g = cv.gen
    angle = (math.pi / 2 if tx.rand(g) < 0.3 else 0.0) + tx.rand(g, -0.1, 0.1)
    x, y = tx.rotate(cv.x, cv.y, angle)
    lay = tx.tile_layout(x, y, tx.randint(g, 1, 7), tx.randint(g, 1, 3), g,
                         joint=tx.rand(g, 0.003, 0.01), row_offset=tx.rand(g, 0.0, 1.0),
                         offset_jitter=0.5, corner=0.002)
    # One board fills the sample; several are separated by dark, rough gaps.
    board = tx.edge_step(0.0, 0.004, lay.inside, cv.px) if lay.count > 1 else torch.ones_like(x)
    # Rings are iso-distance lines from the log axis; a cut plane off the axis, tilted
    # against it, shows them as near-parallel lines and cathedral arches.
    axis = tx.per_id(lay.ids, lay.count, g, -2.0, 2.0)
    offset = tx.per_id(lay.ids, lay.count, g, 0.05, 0.5)
    lean = tx.per_id(lay.ids, lay.count, g, -0.3, 0.3)
    wobble = tx.fbm(x * 0.25, y, 8, g, 3)  # ring distortion, slow along the grain
    radial = torch.hypot(y - axis + 0.03 * wobble, offset + lean * x) * tx.rand(g, 10.0, 30.0)
    ring = torch.frac(radial)
    # Earlywood darkens gradually into latewood, which ends abruptly at the next ring;
    # rings differ in width of growth season, hence in contrast.
    contrast = tx.per_id(radial.long() % 64, 64, g, 0.5, 1.0)
    late = contrast * tx.smoothstep(0.3, 0.97, ring) ** 2
    fibre = tx.fbm(x * 0.05, y, 96, g, 3)  # fine streaks along the grain
    streak = tx.fbm(x * 0.2, y, 4, g, 3)  # broad colour variation along the board
    early = tx.palette_color(g, "wood", 0.15).view(3, 1, 1)
    tone = tx.per_id(lay.ids, lay.count, g, 0.8, 1.2) * (1 + 0.15 * streak)
    varnished = tx.rand(g) < 0.5
    r_base = tx.rand(g, 0.15, 0.3) if varnished else tx.rand(g, 0.45, 0.7)
    albedo = early * (tone * (1 - tx.rand(g, 0.35, 0.6) * late) * (1 + 0.2 * fibre))
    relief = 0.0003 if varnished else 0.001  # raw wood keeps its open grain
    return _Surface(
        height=board * (0.006 + relief * (late + fibre)
                        + _tilt(lay.ids, lay.count, lay.u, lay.v, g, 0.01)),
        albedo=albedo * (0.3 + 0.7 * board),
        roughness=torch.lerp(torch.full_like(x, 0.8), r_base + 0.06 * late + 0.04 * fibre, board),
        specular=0.6 + 0.4 * board,
    )


def _metal_scratched(cv: _Canvas) -> _Surface:
    """Polished or brushed metal with scratches (grooves, rougher) and tarnish."""
    g, x, y = cv.gen, cv.x, cv.y
    angle = tx.rand(g, 0.0, math.pi)
    xr, yr = tx.rotate(x, y, angle)
    brushed = tx.rand(g) * tx.fbm(xr * 0.04, yr, 192, g, 2)
    scratch = tx.scratches(x, y, g, tx.randint(g, 15, 90), length=(0.1, 1.5),
                           width=(0.004, 0.012), angle=angle, spread=tx.rand(g, 0.2, math.pi))
    tarnish = tx.fbm(x, y, 3, g, 4, basis=tx.value_noise).clamp_min(0)
    return _Surface(
        height=0.0004 * brushed - 0.0025 * scratch + 0.002 * tx.fbm(x, y, 3, g, 2),
        albedo=_grey(0.9 + 0.1 * scratch - 0.3 * tarnish),
        roughness=tx.rand(g, 0.12, 0.4) * (1 + 0.5 * tarnish) + 0.05 * brushed + 0.2 * scratch,
        specular=1 - 0.2 * tarnish,
    )


def _metal_dented(cv: _Canvas) -> _Surface:
    """Dented (and sometimes hammered) metal; dent bottoms are worn rougher."""
    g, x, y = cv.gen, cv.x, cv.y
    dents = tx.bumps(x, y, g, tx.randint(g, 6, 30), radius=(0.04, 0.25), aspect=(0.04, 0.12))
    wear = dents / dents.max().clamp_min(1e-6)  # 1 at the deepest dent
    height = -dents
    if tx.rand(g) < 0.5:  # hammered: one shallow dimple per cell, ridges along the borders
        cells = tx.voronoi(x, y, tx.randint(g, 8, 24), g, 0.8)
        height = height + tx.rand(g, 0.1, 0.2) * cells.size * (cells.f1 / cells.size) ** 2
    scratch = tx.scratches(x, y, g, tx.randint(g, 0, 20), length=(0.1, 0.8),
                           width=(0.004, 0.01))
    smudge = tx.fbm(x, y, 4, g, 3, basis=tx.value_noise)
    return _Surface(
        height=height - 0.002 * scratch,
        albedo=_grey(0.9 - 0.1 * wear + 0.05 * smudge),
        roughness=tx.rand(g, 0.15, 0.45) + 0.1 * wear + 0.05 * smudge + 0.15 * scratch,
        specular=1 - 0.1 * wear,
    )


def _leather(cv: _Canvas) -> _Surface:
    """Pebbled leather: domed cells separated by dark, rough creases, with pores."""
    g = cv.gen
    x, y = tx.domain_warp(cv.x, cv.y, g, tx.rand(g, 0.02, 0.06), 4)
    cells = tx.voronoi(x, y, tx.randint(g, 14, 40), g)
    pebble = tx.smoothstep(0.0, tx.rand(g, 0.15, 0.35) * cells.size, cells.edge)
    pores = tx.fbm(cv.x, cv.y, 128, g, 2)
    wrinkle = tx.fbm(cv.x, cv.y, 6, g, 4)
    tone = tx.per_id(cells.ids, cells.count, g, 0.92, 1.08)
    color = tx.palette_color(g, "leather", 0.15).view(3, 1, 1)
    return _Surface(
        height=0.005 * pebble + 0.0003 * pores + 0.003 * wrinkle,
        albedo=color * (tone * (0.55 + 0.45 * pebble) * (1 + 0.08 * wrinkle)),
        roughness=tx.rand(g, 0.3, 0.55) + 0.15 * (1 - pebble) + 0.04 * pores,
        specular=0.8 + 0.2 * pebble,
    )


def _stone(cv: _Canvas) -> _Surface:
    """Rough rock or granite: warped ridged relief, mineral grains, cracks, crevices."""
    g = cv.gen
    x, y = tx.domain_warp(cv.x, cv.y, g, tx.rand(g, 0.05, 0.2), 3)
    relief = tx.fbm(x, y, tx.randint(g, 2, 5), g, 6, ridged=True)
    detail = tx.fbm(cv.x, cv.y, 32, g, 4)
    grains = tx.voronoi(cv.x, cv.y, tx.randint(g, 40, 90), g)
    speck = tx.rand(g, 0.2, 0.9) * (tx.per_id(grains.ids, grains.count, g) - 0.5)
    # Cracks: the borders of large warped cells, open only where a mask noise allows.
    plates = tx.voronoi(x, y, tx.randint(g, 2, 6), g)
    opened = tx.smoothstep(-0.1, 0.3, tx.fbm(cv.x, cv.y, 2, g, 2)) * tx.rand(g)
    crack = opened * (1 - tx.edge_step(0.0, 0.015, plates.edge, cv.px))
    # Blotches of a second mineral colour: mostly a shade of the first, sometimes another.
    first = tx.palette_color(g, "stone")
    second = tx.palette_color(g, "stone") if tx.rand(g) < 0.3 else first * tx.rand(g, 0.4, 0.8)
    color = tx.mix(first, second, tx.smoothstep(-0.5, 0.5, tx.fbm(x, y, 3, g, 4)))
    return _Surface(
        height=tx.rand(g, 0.02, 0.05) * relief + 0.004 * detail - 0.01 * crack,
        albedo=color * ((0.6 + 0.5 * relief) * (1 + speck) * (1 + 0.15 * detail)
                        * (1 - 0.6 * crack)),
        roughness=tx.rand(g, 0.5, 0.75) + 0.15 * (1 - relief) + 0.05 * detail + 0.1 * crack,
        specular=0.8 + 0.2 * relief - 0.3 * crack,
    )


def _marble(cv: _Canvas) -> _Surface:
    """Polished marble with warped veins, sometimes cut into floor tiles."""
    g = cv.gen
    x, y = tx.domain_warp(cv.x, cv.y, g, tx.rand(g, 0.05, 0.15), 2, 3)
    xr, yr = tx.rotate(x, y, tx.rand(g, 0.0, math.pi))
    # Classic turbulence marble: bands of a sine, displaced by folded (|noise|) fBm.
    turb = tx.fbm(x, y, 2, g, 5, ridged=True)
    phase = math.pi * tx.rand(g, 0.7, 1.5) * xr + tx.rand(g, 2.0, 4.0) * turb
    broad = (1 - torch.sin(phase).abs()) ** 4
    # Thin veins: the zero-crossings of an independent noise, stretched along the bands.
    thin = (1 - tx.fbm(xr, 0.35 * yr, 3, g, 3).abs()) ** 60
    vein = (tx.rand(g, 0.4, 0.9) * broad + 0.8 * thin).clamp_max(1)
    cloud = tx.fbm(cv.x, cv.y, 4, g, 5)
    base = tx.palette_color(g, "marble", 0.1).view(3, 1, 1) * (1 + 0.1 * cloud)
    face = _Surface(
        height=-0.0015 * thin + 0.0003 * tx.fbm(cv.x, cv.y, 64, g, 2),
        albedo=tx.mix(base, tx.palette_color(g, "marble", 0.1), vein),
        roughness=tx.rand(g, 0.08, 0.2) + 0.1 * thin + 0.02 * cloud,
        specular=torch.ones_like(x),
    )
    if tx.rand(g) < 0.5:
        return face
    n = tx.randint(g, 2, 5)
    lay = tx.tile_layout(cv.x, cv.y, n, n, g, joint=tx.rand(g, 0.004, 0.012), corner=0.002)
    face.height = face.height + _tilt(lay.ids, lay.count, lay.u, lay.v, g, 0.01)
    return _jointed(face, lay.inside, cv, bevel=0.004, depth=0.003, joint_rough=0.8)


def _flagstone(cv: _Canvas) -> _Surface:
    """Irregular paving stones (warped Voronoi cells) set in mortar at uneven heights."""
    g = cv.gen
    x, y = tx.domain_warp(cv.x, cv.y, g, 0.05, 4)
    cells = tx.voronoi(x, y, tx.randint(g, 3, 7), g, 0.9)
    relief = tx.fbm(cv.x, cv.y, 8, g, 5)
    lift = tx.per_id(cells.ids, cells.count, g, 0.0, 0.006)  # stones settle unevenly
    which = tx.per_id(cells.ids, cells.count, g)
    color = tx.mix(tx.palette_color(g, "stone"), tx.palette_color(g, "stone"), which)
    face = _Surface(
        height=lift + 0.004 * relief,
        albedo=color * (1 + 0.25 * relief),
        roughness=tx.rand(g, 0.5, 0.75) - 0.1 * relief,
        specular=torch.ones_like(x),
    )
    inside = cells.edge - tx.rand(g, 0.01, 0.025) + 0.008 * tx.fbm(cv.x, cv.y, 24, g, 3)
    return _jointed(face, inside, cv, bevel=tx.rand(g, 0.01, 0.03), depth=0.015,
                    joint_rough=tx.rand(g, 0.85, 0.93))


def _fabric(cv: _Canvas) -> _Surface:
    """Woven fabric: over/under threads of two colours, with fibre fuzz (fine relief)."""
    g = cv.gen
    x, y = tx.rotate(cv.x, cv.y, tx.rand(g, 0.0, math.pi))
    freq = tx.rand(g, 25.0, 70.0) * math.pi  # threads per half-width times pi
    wx, wy = torch.sin(freq * x), torch.sin(freq * y)
    # Plain weave: warp threads lie on top where the weft dips, and the other way round.
    warp = (0.5 + 0.5 * torch.cos(freq * y)) * (wx > 0).float()
    weft = (0.5 + 0.5 * torch.cos(freq * x)) * (wx <= 0).float()
    thread = torch.maximum(warp * (0.6 + 0.4 * wy.abs()), weft * (0.6 + 0.4 * wy.abs()))
    fuzz = tx.fbm(cv.x, cv.y, 160, g, 2)
    first, second = tx.palette_color(g, "leather", 0.3), tx.palette_color(g, "stone", 0.3)
    is_warp = (warp > weft).float()
    color = (first.view(3, 1, 1) * is_warp + second.view(3, 1, 1) * (1 - is_warp))
    return _Surface(
        height=(0.4 + 0.6 * thread) * (math.pi / freq) * tx.rand(g, 0.15, 0.35)
        + 0.0002 * fuzz,
        albedo=color * (0.5 + 0.5 * thread) * (1 + 0.1 * fuzz),
        roughness=tx.rand(g, 0.55, 0.85) + 0.1 * (1 - thread),
        specular=0.5 + 0.5 * thread,
    )


def _pitted(cv: _Canvas) -> _Surface:
    """Foam, pumice or pitted stone and cast metal: dense small round pits in a rough,
    gently undulating body."""
    g = cv.gen
    pits = tx.voronoi(cv.x, cv.y, tx.randint(g, 30, 90), g)
    depth = tx.rand(g, 0.1, 0.25) * pits.size
    # A spherical cap per cell whose radius is a random fraction of the cell.
    radius = tx.per_id(pits.ids, pits.count, g, 0.25, 0.6) * pits.size
    cap = (1 - (pits.f1 / radius) ** 2).clamp_min(0)
    undulation = tx.fbm(cv.x, cv.y, 4, g, 4)
    grain = tx.fbm(cv.x, cv.y, 96, g, 3)
    color = tx.palette_color(g, "stone", 0.2).view(3, 1, 1)
    return _Surface(
        height=-depth * cap + 0.006 * undulation + 0.0005 * grain,
        albedo=color * (0.85 - 0.35 * cap) * (1 + 0.1 * grain),
        roughness=tx.rand(g, 0.45, 0.8) + 0.1 * cap + 0.05 * grain,
        specular=0.9 - 0.3 * cap,
    )


def _dome(inside: Tensor, reach: float) -> Tensor:
    """A rounded profile rising from 0 at a border to 1 a distance ``reach`` inside it
    (a quarter ellipse: steep at the border, flat on top), ``(H, W)``."""
    t = (inside / reach).clamp(0, 1)
    return (1 - (1 - t) ** 2).sqrt()


def _cobbles(cv: _Canvas) -> _Surface:
    """Uneven cobbles and fieldstones: rounded stones of several sizes and heights in
    mortar. Their domes are relief at the scale of several pixels, of which the Deschaintre
    files have about three times as much as the default kinds on average (MODEL_CARD.md,
    session 17)."""
    g = cv.gen
    x, y = tx.domain_warp(cv.x, cv.y, g, tx.rand(g, 0.03, 0.08), 4)
    cells = tx.voronoi(x, y, tx.randint(g, 4, 12), g, 0.9)
    dome = _dome(cells.edge, tx.rand(g, 0.3, 0.6) * cells.size)
    rise = tx.per_id(cells.ids, cells.count, g, 0.5, 1.0) * tx.rand(g, 0.1, 0.25) * cells.size
    detail = tx.fbm(cv.x, cv.y, 24, g, 4)
    which = tx.per_id(cells.ids, cells.count, g)
    color = tx.mix(tx.palette_color(g, "stone"), tx.palette_color(g, "brick", 0.2), which)
    face = _Surface(
        height=rise * dome + 0.003 * detail,
        albedo=color * ((0.75 + 0.25 * dome) * (1 + 0.2 * detail)),
        roughness=tx.rand(g, 0.45, 0.75) + 0.1 * (1 - dome) + 0.05 * detail,
        specular=0.8 + 0.2 * dome,
    )
    inside = cells.edge - tx.rand(g, 0.005, 0.02)
    return _jointed(face, inside, cv, bevel=tx.rand(g, 0.005, 0.015), depth=0.0,
                    joint_rough=tx.rand(g, 0.85, 0.93))


def _cushions(cv: _Canvas) -> _Surface:
    """Domed squares: quilted or padded leather, embossed tiles, bumpy metal plates. Each
    square swells from its seam to a flat top."""
    g = cv.gen
    x, y = tx.rotate(cv.x, cv.y, tx.rand(g, 0.0, math.pi / 2) if tx.rand(g) < 0.5 else 0.0)
    n = tx.randint(g, 3, 10)
    lay = tx.tile_layout(x, y, n, n, g, joint=tx.rand(g, 0.004, 0.02),
                         corner=tx.rand(g, 0.0, 0.4) / n)
    dome = _dome(lay.inside, tx.rand(g, 0.5, 1.0) / n)  # 1 / n: the half-width
    pores = tx.fbm(cv.x, cv.y, 128, g, 2)
    wrinkle = tx.fbm(cv.x, cv.y, 8, g, 4)
    palette = ("leather", "tile", "stone")[tx.randint(g, 0, 3)]
    color = tx.palette_color(g, palette, 0.15).view(3, 1, 1)
    tone = tx.per_id(lay.ids, lay.count, g, 0.9, 1.1)
    return _Surface(
        height=(tx.rand(g, 0.1, 0.3) / n * dome + 0.0003 * pores + 0.002 * wrinkle
                + _tilt(lay.ids, lay.count, lay.u, lay.v, g, 0.06)),  # panels sit askew
        albedo=color * (tone * (0.6 + 0.4 * dome) * (1 + 0.08 * wrinkle)),
        roughness=tx.rand(g, 0.2, 0.6) + 0.15 * (1 - dome) + 0.04 * pores,
        specular=0.7 + 0.3 * dome,
    )


def _plain(cv: _Canvas) -> _Surface:
    """Plain finishes: paint, plastic, paper, polished or brushed metal. Nearly uniform
    maps, from mirror-smooth to matte, with faint mottling and a gentle waviness, so the
    network learns a uniform sample under the flash's falloff and (when smooth) under a
    clipped near highlight."""
    g = cv.gen
    mottle = tx.fbm(cv.x, cv.y, tx.randint(g, 2, 6), g, 3, basis=tx.value_noise)
    grain = tx.fbm(cv.x, cv.y, 128, g, 2)
    amount = tx.rand(g, 0.0, 0.08)  # 0: exactly uniform maps
    palette = ("tile", "marble", "leather", "stone")[tx.randint(g, 0, 4)]
    color = tx.palette_color(g, palette, 0.3).view(3, 1, 1)
    return _Surface(
        height=tx.rand(g, 0.0, 0.004) * tx.fbm(cv.x, cv.y, 3, g, 3) + 0.0002 * amount * grain,
        albedo=color * (1 + amount * mottle),
        roughness=math.exp(tx.rand(g, math.log(0.08), math.log(0.8))) * (1 + amount * mottle),
        specular=1 + 0.5 * amount * mottle,
    )


@dataclass(frozen=True)
class _Kind:
    """A material kind and its weights in dielectric and in metallic draws (0 = never)."""

    build: Callable[[_Canvas], _Surface]
    dielectric: float
    metallic: float

    def weight(self, metallic: bool) -> float:
        return self.metallic if metallic else self.dielectric


# Tiles and leather may be metallic (metal floor plates, foil-finished leather), at half
# the weight of the metal kinds, so that most metallic materials are plain metal.
_KINDS: dict[str, _Kind] = {
    "tiles": _Kind(_tiles, 1.0, 0.5),
    "bricks": _Kind(_bricks, 1.0, 0.0),
    "wood": _Kind(_wood, 1.0, 0.0),
    "metal_scratched": _Kind(_metal_scratched, 0.0, 1.0),
    "metal_dented": _Kind(_metal_dented, 0.0, 1.0),
    "leather": _Kind(_leather, 1.0, 0.5),
    "stone": _Kind(_stone, 1.0, 0.0),
    "marble": _Kind(_marble, 1.0, 0.0),
    "flagstone": _Kind(_flagstone, 1.0, 0.0),
}
KINDS: tuple[str, ...] = tuple(_KINDS)
# Kinds drawn only when named in ``kinds`` (adding them to the default draw would change
# every seeded test set): the small bumps real samples have (fabric, pitted), plain,
# nearly uniform finishes, and relief at the scale of several pixels (cobbles, cushions).
_EXTRA_KINDS: dict[str, _Kind] = {
    "fabric": _Kind(_fabric, 1.0, 0.0),
    "pitted": _Kind(_pitted, 1.0, 0.5),
    "plain": _Kind(_plain, 1.0, 1.0),
    "cobbles": _Kind(_cobbles, 1.0, 0.0),
    "cushions": _Kind(_cushions, 1.0, 0.5),
}
_KINDS.update(_EXTRA_KINDS)
EXTRA_KINDS: tuple[str, ...] = tuple(_EXTRA_KINDS)


def _shade(surf: _Surface, metal: Tensor | None, gen: torch.Generator,
           strength: float) -> SVBRDF:
    """Turn a surface into SVBRDF maps, ``(1, C, H, W)``.

    Dielectrics keep their albedo and get a grey F0 around 0.04; metals (``metal`` = F0,
    ``(3,)``) get a coloured F0 modulated by the albedo's luminance and a dark diffuse.
    """
    if metal is None:
        d = surf.albedo
        s = _grey(0.04 * math.exp(tx.rand(gen, -0.5, 0.5)) * surf.specular)
    else:
        lum = tx.luminance(surf.albedo)
        peak = lum.max().clamp_min(1e-6)
        s = metal.view(3, 1, 1) * ((0.75 + 0.25 * lum / peak) * surf.specular)
        d = (surf.albedo * (METAL_DIFFUSE / peak)).clamp_max(1.25 * METAL_DIFFUSE)
    n = tx.height_to_normal(surf.height, strength)
    maps = (n, d.clamp(0, 1), surf.roughness.clamp(0.08, 0.95)[None], s.clamp(0, 1))
    return SVBRDF(*(m.unsqueeze(0).contiguous() for m in maps))


@register("material", "procedural")
class ProceduralMaterial:
    """An infinite, deterministic source of varied procedural SVBRDFs.

    Args:
        seed: base seed; material ``index`` uses ``seed * 1_000_003 + index``.
        kinds: kinds to draw from (``KINDS`` and ``EXTRA_KINDS``), ``None`` for ``KINDS``.
        metallic_fraction: probability that a material is metallic. Metal kinds are
            always metallic, tiles and leather either, the others never; when none of
            ``kinds`` fits the drawn choice, the kinds decide.
    """

    def __init__(self, seed: int = 0, kinds: Sequence[str] | None = None,
                 metallic_fraction: float = 0.3) -> None:
        names = [kinds] if isinstance(kinds, str) else list(KINDS if kinds is None else kinds)
        unknown = [k for k in names if k not in _KINDS]
        if unknown or not names:
            raise ConfigError(f"material=procedural: unknown kinds {unknown or names}; "
                              f"known kinds: {', '.join(KINDS + EXTRA_KINDS)}")
        if not 0.0 <= metallic_fraction <= 1.0:
            raise ConfigError(f"material=procedural: metallic_fraction must be in [0, 1], "
                              f"got {metallic_fraction}")
        self.seed, self.kinds, self.metallic_fraction = int(seed), names, float(metallic_fraction)

    def describe(self, index: int) -> tuple[str, bool]:
        """The kind of material ``index`` and whether it is metallic (cheap, no maps)."""
        _, kind, metallic = self._plan(index)
        return kind, metallic

    def _plan(self, index: int) -> tuple[torch.Generator, str, bool]:
        gen = torch.Generator().manual_seed((self.seed * 1_000_003 + index) % 2**63)
        metallic = tx.rand(gen) < self.metallic_fraction
        weights = torch.tensor([_KINDS[k].weight(metallic) for k in self.kinds])
        if not weights.any():  # no selected kind fits the drawn choice: the kinds decide
            metallic = not metallic
            weights = torch.tensor([_KINDS[k].weight(metallic) for k in self.kinds])
        kind = self.kinds[int(torch.multinomial(weights, 1, generator=gen))]
        return gen, kind, metallic

    def __call__(self, index: int, resolution: int = 256) -> SVBRDF:
        """Material ``index`` at ``resolution`` x ``resolution``, ``(1, C, res, res)``."""
        return self.with_height(index, resolution)[0]

    def with_height(self, index: int, resolution: int = 256) -> tuple[SVBRDF, Tensor]:
        """Material ``index`` and the height field its normals derive from.

        Returns:
            the validated maps ``(1, C, res, res)`` and the heights ``(1, 1, res, res)``
            in world units (before the material's normal strength factor).
        """
        if resolution < 2:
            raise ConfigError(f"material=procedural: resolution must be >= 2, got {resolution}")
        gen, kind, metallic = self._plan(index)
        metal = None
        if metallic:
            f0 = torch.tensor(list(METALS.values())[tx.randint(gen, 0, len(METALS))])
            metal = f0 * tx.uniform(gen, 0.95, 1.0)
        x, y = tx.grid(resolution)
        surf = _KINDS[kind].build(_Canvas(x, y, 2 / (resolution - 1), gen))
        svbrdf = _shade(surf, metal, gen, tx.rand(gen, 0.8, 1.2))
        return svbrdf.validate(f"procedural material {index}"), surf.height[None, None]
