"""Seeded torch texture primitives for procedural SVBRDFs.

Every primitive works on world coordinates of the sample square [-1, 1]^2 (x right,
y up, CONVENTIONS section 1), so features keep their size in world units at any
resolution. Randomness comes only from an explicit ``torch.Generator``, and the number
of values drawn never depends on the resolution: one generator state gives the same
texture at every resolution. Lattice primitives (noise, Voronoi cells, tile layouts)
are periodic with period 2 in x and y, so any coordinate (rotated, warped) is valid
and unrotated textures tile.

Shapes: coordinates and scalar fields are ``(H, W)``, colours ``(3,)``, colour maps
``(3, H, W)``, normal maps ``(3, H, W)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from nfp.physics.render import pixel_grid
from nfp.physics.svbrdf import normalize

Basis = Callable[[Tensor, Tensor, int, torch.Generator], Tensor]


# ---- coordinates and random draws ---------------------------------------------------
def grid(resolution: int, dtype: torch.dtype = torch.float32) -> tuple[Tensor, Tensor]:
    """World coordinates ``(x, y)`` of the ``resolution``^2 pixel grid, each ``(H, W)``."""
    p = pixel_grid(resolution, resolution, dtype)[0]
    return p[0], p[1]


def rotate(x: Tensor, y: Tensor, angle: float) -> tuple[Tensor, Tensor]:
    """Coordinates rotated by ``angle`` radians (counter-clockwise), each ``(H, W)``."""
    c, s = math.cos(angle), math.sin(angle)
    return c * x + s * y, -s * x + c * y


def uniform(gen: torch.Generator, lo: float, hi: float, size: tuple[int, ...] = ()) -> Tensor:
    """Uniform draws in [lo, hi), ``size``."""
    return lo + (hi - lo) * torch.rand(size, generator=gen)


def rand(gen: torch.Generator, lo: float = 0.0, hi: float = 1.0) -> float:
    """One uniform draw in [lo, hi)."""
    return float(uniform(gen, lo, hi))


def randint(gen: torch.Generator, lo: int, hi: int) -> int:
    """One integer draw in [lo, hi)."""
    return int(torch.randint(lo, hi, (), generator=gen))


def per_id(ids: Tensor, count: int, gen: torch.Generator, lo: float = 0.0,
           hi: float = 1.0) -> Tensor:
    """One uniform value in [lo, hi) per id (tile, cell, plank), looked up per pixel.

    Args:
        ids: integer ids in [0, count), any shape.
    Returns:
        values of the shape of ``ids``.
    """
    return uniform(gen, lo, hi, (count,))[ids]


def smoothstep(e0: float, e1: float, t: Tensor) -> Tensor:
    """Hermite step from 0 at ``e0`` to 1 at ``e1``, elementwise."""
    u = ((t - e0) / (e1 - e0)).clamp(0, 1)
    return u * u * (3 - 2 * u)


def edge_step(e0: float, e1: float, t: Tensor, pixel: float) -> Tensor:
    """Antialiased :func:`smoothstep`: widened about its centre to at least ``pixel``.

    The centre stays put, so the edge lies at the same world position at every resolution.
    """
    centre, half = (e0 + e1) / 2, max(e1 - e0, pixel) / 2
    return smoothstep(centre - half, centre + half, t)


# ---- lattice noise -------------------------------------------------------------------
def _lattice(x: Tensor, y: Tensor, cells: int) -> tuple[Tensor, Tensor, Tensor]:
    """The pixel's lattice cell and its fractional position ``(fx, fy)`` in that cell.

    The sample's side spans ``cells`` lattice cells and the lattice wraps (period 2).
    The cell is returned as its flat index ``(H, W)`` into a table made by
    :func:`_padded`, so its neighbours are at fixed offsets and need no modulo.
    """
    u = (x + 1) * (cells / 2)
    v = (y + 1) * (cells / 2)
    i, j = torch.floor(u), torch.floor(v)
    k = (j.long() % cells + 1) * (cells + 2) + i.long() % cells + 1
    return k, u - i, v - j


def _padded(table: Tensor) -> Tensor:
    """A ``(cells, cells, ...)`` lattice table (row = j), wrapped by one cell on every side
    and flattened to ``((cells + 2)^2, ...)``."""
    wrap = torch.arange(-1, table.shape[0] + 1) % table.shape[0]
    return table[wrap][:, wrap].flatten(0, 1)


def _interpolate(corner: Callable[[int, int], Tensor], fx: Tensor, fy: Tensor) -> Tensor:
    """Quintic-faded bilinear blend of ``corner(dx, dy)`` over the four cell corners."""
    wx = fx * fx * fx * (fx * (fx * 6 - 15) + 10)
    wy = fy * fy * fy * (fy * (fy * 6 - 15) + 10)
    bottom = torch.lerp(corner(0, 0), corner(1, 0), wx)
    top = torch.lerp(corner(0, 1), corner(1, 1), wx)
    return torch.lerp(bottom, top, wy)


def gradient_noise(x: Tensor, y: Tensor, cells: int, gen: torch.Generator) -> Tensor:
    """Periodic Perlin gradient noise in about [-1, 1] (mean 0), ``(H, W)``.

    Args:
        x, y: world coordinates ``(H, W)``.
        cells: lattice cells across the sample (the feature frequency).
    """
    angle = _padded(uniform(gen, 0.0, 2 * math.pi, (cells, cells)))
    gx, gy = torch.cos(angle), torch.sin(angle)
    k, fx, fy = _lattice(x, y, cells)

    def corner(dx: int, dy: int) -> Tensor:
        kc = k + (dy * (cells + 2) + dx)
        return gx[kc] * (fx - dx) + gy[kc] * (fy - dy)

    return _interpolate(corner, fx, fy) * math.sqrt(2)


def value_noise(x: Tensor, y: Tensor, cells: int, gen: torch.Generator) -> Tensor:
    """Periodic value noise in [-1, 1]: blobby, with a non-zero value at lattice points.

    Args:
        x, y: world coordinates ``(H, W)``.
        cells: lattice cells across the sample.
    Returns:
        ``(H, W)``.
    """
    value = _padded(uniform(gen, -1.0, 1.0, (cells, cells)))
    k, fx, fy = _lattice(x, y, cells)
    return _interpolate(lambda dx, dy: value[k + (dy * (cells + 2) + dx)], fx, fy)


def fbm(x: Tensor, y: Tensor, cells: int, gen: torch.Generator, octaves: int = 5,
        gain: float = 0.5, ridged: bool = False, basis: Basis = gradient_noise) -> Tensor:
    """Fractal sum of ``octaves`` noise octaves (frequency doubling), ``(H, W)``.

    The result is divided by the total amplitude, so it stays in about [-1, 1]
    (``ridged``: in [0, 1], sharp crests where the basis crosses zero).
    """
    total, amp, norm = torch.zeros_like(x), 1.0, 0.0
    for octave in range(octaves):
        n = basis(x, y, cells * 2**octave, gen)
        total = total + amp * ((1 - n.abs()) ** 2 if ridged else n)
        norm += amp
        amp *= gain
    return total / norm


def domain_warp(x: Tensor, y: Tensor, gen: torch.Generator, amount: float, cells: int,
                octaves: int = 3) -> tuple[Tensor, Tensor]:
    """Coordinates displaced by two fBm fields of ``amount`` world units, each ``(H, W)``."""
    return (x + amount * fbm(x, y, cells, gen, octaves),
            y + amount * fbm(x, y, cells, gen, octaves))


# ---- cellular patterns ---------------------------------------------------------------
@dataclass
class Cells:
    """A Voronoi (Worley) diagram sampled on a pixel grid; distances in world units.

    Attributes:
        f1: distance to the nearest feature point, ``(H, W)``.
        edge: distance to the nearest cell border, ``(H, W)`` (0 on the border).
        ids: long id of the pixel's cell in [0, count), ``(H, W)``.
        count: number of distinct cell ids.
        size: mean cell diameter.
    """

    f1: Tensor
    edge: Tensor
    ids: Tensor
    count: int
    size: float


def voronoi(x: Tensor, y: Tensor, cells: int, gen: torch.Generator,
            jitter: float = 0.9) -> Cells:
    """Periodic Voronoi cells: one feature point per lattice cell, jittered by ``jitter``.

    The border distance is the distance to the nearest bisector between the pixel's
    feature point and its neighbours in a 3 x 3 lattice window: continuous, so safe to
    turn into heights and normals, and exact except in rare sub-pixel spots for
    ``jitter`` <= 0.9 (a 5 x 5 window would be exact but five times slower).
    """
    ox, oy = _padded(0.5 + jitter * uniform(gen, -0.5, 0.5, (cells, cells, 2))).unbind(1)
    ids = _padded(torch.arange(cells * cells).view(cells, cells))
    k, fx, fy = _lattice(x, y, cells)
    win = torch.arange(-1, 2)
    dy, dx = (t.reshape(9, 1, 1) for t in torch.meshgrid(win, win, indexing="ij"))
    k = k + (dy * (cells + 2) + dx)  # (9, H, W) the 3 x 3 window of candidate cells
    px = ox[k] + (dx - fx)  # candidate point relative to the pixel, lattice units
    py = oy[k] + (dy - fy)
    dist2, near = (px * px + py * py).min(0, keepdim=True)
    ax, ay = px.gather(0, near), py.gather(0, near)
    # Distance from the pixel to the bisector between the nearest point a and each b.
    ex, ey = px - ax, py - ay
    bisector = ((px + ax) * ex + (py + ay) * ey) / (2 * (ex * ex + ey * ey).sqrt().clamp_min(1e-6))
    bisector.scatter_(0, near, math.inf)  # a is not its own neighbour
    unit = 2 / cells  # world units per lattice cell
    return Cells(
        f1=dist2[0].sqrt() * unit,
        edge=bisector.amin(0) * unit,
        ids=ids[k.gather(0, near)[0]],
        count=cells * cells,
        size=unit,
    )


@dataclass
class TileLayout:
    """A grid of (rounded) rectangular tiles or bricks; distances in world units.

    Attributes:
        inside: signed distance to the tile's border, positive on the tile, negative
            in the joint, ``(H, W)``.
        ids: long id of the pixel's tile in [0, count), ``(H, W)``.
        count: number of distinct tile ids.
        u, v: position relative to the tile centre along x and y, ``(H, W)``.
    """

    inside: Tensor
    ids: Tensor
    count: int
    u: Tensor
    v: Tensor


def tile_layout(x: Tensor, y: Tensor, rows: int, cols: int, gen: torch.Generator,
                joint: float, row_offset: float = 0.0, offset_jitter: float = 0.0,
                size_jitter: float = 0.0, corner: float = 0.0) -> TileLayout:
    """Rows of tiles (``row_offset`` = 0.5 gives a running brick bond).

    Args:
        x, y: world coordinates ``(H, W)``.
        rows, cols: tiles across the sample vertically and horizontally.
        joint: mortar/grout width.
        row_offset: shift of every other row in tile widths.
        offset_jitter: random extra shift per row, in tile widths.
        size_jitter: random per-tile shrink of the tile, world units (uneven joints).
        corner: corner rounding radius.
    """
    width, height = 2 / cols, 2 / rows
    v = (1 - y) / height  # rows counted from the top edge
    row = torch.floor(v)
    shift = row_offset * (row % 2) + per_id(row.long() % rows, rows, gen, 0, offset_jitter)
    u = (x + 1) / width + shift
    col = torch.floor(u)
    ids = (row.long() % rows) * cols + col.long() % cols
    shrink = per_id(ids, rows * cols, gen, 0, size_jitter)
    lu, lv = (u - col - 0.5) * width, (v - row - 0.5) * -height  # centred, y up
    # Rounded-box signed distance with half extents reduced by the joint and shrink.
    inset = joint / 2 + shrink + corner
    qx = lu.abs() - (width / 2 - inset)
    qy = lv.abs() - (height / 2 - inset)
    outside = torch.hypot(qx.clamp_min(0), qy.clamp_min(0)) + torch.maximum(qx, qy).clamp_max(0)
    return TileLayout(corner - outside, ids, rows * cols, lu, lv)


# ---- sparse features -----------------------------------------------------------------
def _accumulate(count: int, splat: Callable[[slice], Tensor], reduce: str,
                like: Tensor, chunk: int = 16) -> Tensor:
    """Reduce (``"max"`` or ``"sum"``) ``splat(slice)`` ``(k, H, W)`` over chunks of features.

    Chunks bound the memory of the ``(k, H, W)`` temporaries at high resolutions.
    """
    out = torch.zeros_like(like)
    for start in range(0, count, chunk):
        part = splat(slice(start, start + chunk))
        out = torch.maximum(out, part.amax(0)) if reduce == "max" else out + part.sum(0)
    return out


def scratches(x: Tensor, y: Tensor, gen: torch.Generator, count: int,
              length: tuple[float, float], width: tuple[float, float], angle: float = 0.0,
              spread: float = math.pi, depth: tuple[float, float] = (0.3, 1.0)) -> Tensor:
    """Groove profile of ``count`` straight scratches, in [0, 1], ``(H, W)``.

    Each scratch is a parabolic groove whose depth tapers to 0 at its ends; overlapping
    scratches take the deeper one. Directions are ``angle`` +- ``spread`` / 2.
    """
    cx, cy = uniform(gen, -1.2, 1.2, (count,)), uniform(gen, -1.2, 1.2, (count,))
    theta = angle + uniform(gen, -spread / 2, spread / 2, (count,))
    half = uniform(gen, *length, (count,)) / 2
    w = uniform(gen, *width, (count,))
    amp = uniform(gen, *depth, (count,))
    cos, sin = torch.cos(theta), torch.sin(theta)

    def splat(k: slice) -> Tensor:
        dx = x - cx[k, None, None]
        dy = y - cy[k, None, None]
        along = (dx * cos[k, None, None] + dy * sin[k, None, None]) / half[k, None, None]
        across = (dy * cos[k, None, None] - dx * sin[k, None, None]) / w[k, None, None]
        taper = (1 - along * along).clamp_min(0).sqrt()
        return amp[k, None, None] * taper * (1 - across * across).clamp_min(0)

    return _accumulate(count, splat, "max", x)


def bumps(x: Tensor, y: Tensor, gen: torch.Generator, count: int,
          radius: tuple[float, float], aspect: tuple[float, float] = (0.05, 0.2)) -> Tensor:
    """Sum of ``count`` Gaussian bumps (dents when negated), heights in world units.

    A bump of radius R peaks at ``aspect`` * R, so small and large bumps have the same
    slopes (the look of a dent does not depend on its size).

    Returns:
        ``(H, W)``, 0 far from every bump.
    """
    cx, cy = uniform(gen, -1.1, 1.1, (count,)), uniform(gen, -1.1, 1.1, (count,))
    r = uniform(gen, *radius, (count,))
    amp = r * uniform(gen, *aspect, (count,))

    def splat(k: slice) -> Tensor:
        d2 = (x - cx[k, None, None]) ** 2 + (y - cy[k, None, None]) ** 2
        return amp[k, None, None] * torch.exp(-d2 / r[k, None, None] ** 2)

    return _accumulate(count, splat, "sum", x)


# ---- geometry ------------------------------------------------------------------------
def height_to_normal(height: Tensor, strength: float = 1.0) -> Tensor:
    """Unit tangent-space normals of a height field, ``(3, H, W)``.

    Args:
        height: ``(H, W)`` heights in world units (the sample is 2 wide), row 0 at
            the top (y = +1).
        strength: multiplies the slopes (1 = the height field's true geometry).

    Returns:
        n proportional to (-dh/dx, -dh/dy, 1), OpenGL +y up, z > 0.
    """
    rows, cols = height.shape
    hp = F.pad(height[None, None], (1, 1, 1, 1), mode="replicate")[0, 0]
    dh_dx = (hp[1:-1, 2:] - hp[1:-1, :-2]) * ((cols - 1) / 4)  # central difference, step 2/(N-1)
    dh_dy = (hp[:-2, 1:-1] - hp[2:, 1:-1]) * ((rows - 1) / 4)  # row index grows as y falls
    n = torch.stack([-strength * dh_dx, -strength * dh_dy, torch.ones_like(height)])
    return normalize(n, dim=0)


# ---- colour --------------------------------------------------------------------------
# Linear-RGB albedo families (not gamma-encoded), picked per material and jittered.
PALETTES: dict[str, tuple[tuple[float, float, float], ...]] = {
    "tile": ((0.75, 0.74, 0.70), (0.70, 0.60, 0.42), (0.45, 0.16, 0.07), (0.07, 0.18, 0.45),
             (0.09, 0.28, 0.14), (0.03, 0.03, 0.03), (0.30, 0.30, 0.29), (0.05, 0.28, 0.30),
             (0.70, 0.48, 0.10), (0.50, 0.10, 0.08)),
    "mortar": ((0.45, 0.43, 0.40), (0.30, 0.29, 0.27), (0.55, 0.51, 0.45), (0.14, 0.13, 0.12),
               (0.62, 0.60, 0.56)),
    "brick": ((0.36, 0.11, 0.05), (0.26, 0.12, 0.06), (0.45, 0.20, 0.08), (0.50, 0.37, 0.20),
              (0.22, 0.20, 0.19), (0.20, 0.06, 0.04)),
    "wood": ((0.55, 0.34, 0.17), (0.36, 0.18, 0.07), (0.14, 0.07, 0.03), (0.42, 0.16, 0.07),
             (0.30, 0.26, 0.21), (0.62, 0.48, 0.30)),
    "leather": ((0.03, 0.025, 0.02), (0.15, 0.07, 0.03), (0.40, 0.22, 0.10), (0.30, 0.04, 0.03),
                (0.03, 0.05, 0.12), (0.05, 0.12, 0.06), (0.60, 0.57, 0.50)),
    "stone": ((0.30, 0.30, 0.29), (0.45, 0.38, 0.28), (0.12, 0.13, 0.14), (0.50, 0.35, 0.20),
              (0.08, 0.08, 0.08), (0.35, 0.20, 0.15), (0.40, 0.40, 0.36)),
    "marble": ((0.80, 0.78, 0.75), (0.70, 0.60, 0.45), (0.10, 0.25, 0.15), (0.04, 0.04, 0.04),
               (0.60, 0.40, 0.35), (0.55, 0.57, 0.60)),
}


def palette_color(gen: torch.Generator, name: str, jitter: float = 0.1) -> Tensor:
    """A random colour of palette ``name``, jittered in brightness and hue, ``(3,)``."""
    colors = PALETTES[name]
    base = torch.tensor(colors[randint(gen, 0, len(colors))])
    scale = torch.exp(jitter * (1.5 * torch.randn((), generator=gen)
                                + 0.5 * torch.randn(3, generator=gen)))
    return (base * scale).clamp(0, 1)


def mix(a: Tensor, b: Tensor, t: Tensor) -> Tensor:
    """``a`` where ``t`` = 0, ``b`` where ``t`` = 1, ``(3, H, W)``.

    Args:
        a, b: colours ``(3,)`` or colour maps ``(3, H, W)``.
        t: weights ``(H, W)``.
    """
    a = a.view(3, 1, 1) if a.dim() == 1 else a
    b = b.view(3, 1, 1) if b.dim() == 1 else b
    return a + (b - a) * t


def luminance(rgb: Tensor) -> Tensor:
    """Rec. 709 luminance of linear RGB ``(3, H, W)``, ``(H, W)``."""
    return 0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2]
