"""A uniform sample recognised from its photos (``infer.fill=uniform``, the default).

A constant material (one diffuse colour, one roughness, one specular colour, flat) has
seven unknowns, and its two photos hold tens of thousands of measurements of them. For a
given roughness and flash positions the capture is linear in the colours, channel by
channel,

    I_c(x) = A(x) d_c + (B(x) - C(x)) s_c + C(x)

(A: the diffuse shading of d = 1; C, B: the specular lobe with F0 = 0 and 1, from the
exact renderer), so the best colours are a weighted least squares over the pixels neither
photo clips, and the roughness and both flash positions (a hand-held shot is off the
nominal ones) are fitted around it by L-BFGS. Where that constant re-renders *both whole
photos* within :data:`MAX_RESIDUAL` (the RMSE of the gamma-encoded values), or misses
them by image noise alone (:class:`Residual`), the sample is taken as uniform and its
maps are the constant: flat normals, one colour, no disc or ring under a clipped
highlight, where the network draws structure it learned on textured samples (issue 12's
constancy criterion).

Anything a constant cannot explain keeps the network's maps: texture, relief, a grain in
both photos. A cheap test comes first (:func:`radially_uniform`): a uniform sample's photo
is a function of the distance to the flash's foot alone, and a textured one is rejected
by it without a fit; heavy image noise is too (the residual's noise clause bounds no
noise level: it is the radial test that stops a photo drowned in noise). Measured by
``benchmarks/uniform_gate.py``.

What the photos cannot tell apart is not told apart: an albedo falling off radially from
the flash's foot reads as a flash nearer the sample (a uniform sample photographed with a
vignetting lens comes back constant, a little darker).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import Tensor

from nfp.physics.render import (
    DEFAULT_LAMP_INTENSITY,
    ROUGHNESS_FLOOR,
    grid_coords,
    pixel_grid,
    shade,
)
from nfp.physics.svbrdf import SVBRDF

GAMMA = 2.2  # the photos' encoding the residuals are measured in (CONVENTIONS section 3)
# RMSE of the encoded photos against the constant's re-rendering. An ideal 8-bit capture
# of a constant material is off by its quantisation (1/255/sqrt(12) = 0.0011), a hand-held
# one by its image noise too. Fitted whatever the radial test says, 220 textured
# validation and held-out pairs were off by 0.023 or more, 0.021 or more of it structure
# and 0.0058 or more shared by the photos (benchmarks/uniform_gate.py --fit-all).
MAX_RESIDUAL = 0.006
# Past it, the pair is still explained when the residual is image noise: no structure past
# MAX_RESIDUAL, and no more than MAX_SHARED shared by the two photos (a sample's own
# structure shows in both at the same pixels, noise does not; a ratio such as their
# correlation shrinks with the noise and would let a grain through). A 1 % albedo grain
# shares 0.0011 and a 3 % one 0.0034, at any noise (d = 0.4, 256 px), so this passes
# grains to about 1.7 %; the first clause, without noise, to about 2.3 %.
MAX_SHARED = 0.002
# Median absolute deviation of an encoded photo from its radial profile about the
# highlight: up to 0.0071 for the hand-held captures of constant materials the gate takes
# (their image noise shows in it); one of 420 textured validation and held-out pairs came
# under this (0.0051; its fit's residual was 0.062), the others from 0.010
# (benchmarks/uniform_gate.py).
MAX_RADIAL = 0.008
RADIAL_SIDE = 512  # px: the pixel subset the radial test reads (its cost at 4096 px)
# The fit's size: on the constant materials' ideal and hand-held captures, 96 px, 60 steps
# and 32 candidates found the same materials as these (errors within 0.001), in 1.04 s
# rather than 0.67 s a pair; 25 steps left one fit 0.12 off (measured before the colours
# were bounded).
FIT_SIDE = 64  # px: the pixel subset the material and the flash positions are fitted on
ROUGHNESS_GRID = 24  # log-spaced starting roughness candidates in [ROUGHNESS_FLOOR, 1]
LBFGS_STEPS = 40
# near-height factors the fit restarts from when the nominal start does not explain the
# photos (a hand-held near shot is up to 40 % off its height: CONVENTIONS section 5)
RESTARTS = (0.6, 1.5)
BAND = 64  # rows re-rendered at a time for the residual (memory at 4096 px)
# px: smaller captures are not fitted (a few pixels would be explained by a constant
# whatever they show: the fit has thirteen unknowns)
MIN_SIDE = 16


Position = tuple[float, float, float]


@dataclass(frozen=True)
class Residual:
    """How a constant's re-rendering misses a capture pair, in encoded values (RMS over
    pixels and channels; each the larger of the two photos')."""

    rmse: float
    # the part of the RMSE that changes from pixel to pixel (the RMS of neighbour
    # differences over sqrt 2): image noise, or texture at the pixel scale
    noise: float
    # the rest, the structure a constant misses: sqrt(rmse^2 - noise^2), per photo
    structured: float
    # the part the two photos share, sqrt(|covariance|) of their residuals: the sample's
    # own structure is in both photos at the same pixels, image noise is in each on its own
    shared: float
    correlation: float  # the covariance over both residuals' deviations (for the report)

    @property
    def explained(self) -> bool:
        """Within the quantisation (:data:`MAX_RESIDUAL`), or off by image noise alone:
        no structure past :data:`MAX_RESIDUAL`, and no more than :data:`MAX_SHARED`
        shared by the photos (the sample's own structure, at any noise)."""
        return self.rmse <= MAX_RESIDUAL or (self.structured <= MAX_RESIDUAL
                                             and self.shared <= MAX_SHARED)


@dataclass(frozen=True)
class UniformFit:
    """The best constant material of one capture pair and how well it explains them."""

    d: tuple[float, float, float]
    r: float
    s: tuple[float, float, float]
    positions: tuple[Position, Position]  # the near and the far flash (x, y, z)
    residual: Residual

    @property
    def uniform(self) -> bool:
        return self.residual.explained

    def to_json(self) -> dict[str, Any]:
        """The fit as report.json keeps it (``used``: its maps replaced the network's)."""
        return {"used": self.uniform, "residual": asdict(self.residual), "d": list(self.d),
                "r": self.r, "s": list(self.s), "positions": [list(p) for p in self.positions]}

    def svbrdf(self, height: int, width: int, dtype: torch.dtype = torch.float32,
               device: torch.device | str = "cpu") -> SVBRDF:
        """The constant maps ``(1, C, height, width)``."""
        one = SVBRDF.constant(d=self.d, r=self.r, s=self.s, size=1, dtype=dtype, device=device)
        return SVBRDF(*(t.expand(-1, -1, height, width).clone() for t in one.maps().values()))


def _lobes(x: Tensor, position: Tensor, r: Tensor, lamp: float
           ) -> tuple[Tensor, Tensor, Tensor]:
    """A, B, C of the module docstring at points ``x`` ``(1, 3, h, w)`` for the flash at
    ``position`` ``(3,)`` and roughness ``r`` (0-d), ``(h, w)`` each."""
    n = torch.zeros(1, 3, 1, 1, dtype=x.dtype, device=x.device)
    n[:, 2] = 1
    zero, one = torch.zeros_like(n[:, :1]), torch.ones_like(n[:, :1])
    rough = r.reshape(1, 1, 1, 1)
    c = shade(x, n, zero, rough, zero, position, position, lamp)[0, 0]
    b = shade(x, n, zero, rough, one, position, position, lamp)[0, 0]
    a = shade(x, n, one, rough, zero, position, position, lamp)[0, 0] - c
    return a, b, c


def _weights(photo: Tensor) -> Tensor:
    """Least-squares weights that make a linear residual one of the encoded values:
    (d q / d I)^2 for q = I^(1/gamma), ``photo``'s shape."""
    return photo.clamp_min(1e-3).pow(2 / GAMMA - 2)


@dataclass
class _Pixels:
    """The fitted pixel subset of one capture pair: points ``(1, 3, h, w)``, and per
    shot the photo at the near's exposure ``(3, h, w)`` and its weights (0: clipped)."""

    x: Tensor
    photos: tuple[Tensor, Tensor]
    weights: tuple[Tensor, Tensor]

    def solve(self, r: Tensor, positions: tuple[Tensor, Tensor], lamp: float
              ) -> tuple[Tensor, Tensor, Tensor]:
        """The weighted least-squares d, s ``(3,)`` at roughness ``r`` and flash
        ``positions``, and their cost (0-d; differentiable in ``r`` and ``positions``)."""
        terms = []
        for photo, w, position in zip(self.photos, self.weights, positions, strict=True):
            a, b, c = _lobes(self.x, position, r, lamp)
            terms.append((w, a, b - c, photo - c))
        # per channel (3,): the 2 x 2 normal equations of (d, s), and the cost as their
        # quadratic form
        aa = ab = bb = ay = by = yy = 0
        for w, a, spec, y in terms:
            aa, ab, bb = aa + (w * a * a).sum((1, 2)), ab + (w * a * spec).sum((1, 2)), \
                bb + (w * spec * spec).sum((1, 2))
            ay, by = ay + (w * a * y).sum((1, 2)), by + (w * spec * y).sum((1, 2))
            yy = yy + (w * y * y).sum((1, 2))
        d, s = _box_minimum(aa, ab, bb, ay, by)
        cost = yy - 2 * (d * ay + s * by) + aa * d * d + 2 * ab * d * s + bb * s * s
        return d, s, cost.sum()


def _box_minimum(aa: Tensor, ab: Tensor, bb: Tensor, ay: Tensor, by: Tensor
                 ) -> tuple[Tensor, Tensor]:
    """The minimiser over [0, 1]^2 of aa d^2 + 2 ab d s + bb s^2 - 2 (ay d + by s), per
    channel ``(3,)`` each: the unconstrained one where it is inside the square, else the
    best of the four edges' (a convex problem's minimum is on one of them)."""
    tiny = 1e-30
    det = (aa * bb - ab * ab).clamp_min(tiny)
    free = ((bb * ay - ab * by) / det, (aa * by - ab * ay) / det)
    candidates = [free]
    for bound in (0.0, 1.0):
        candidates.append((torch.full_like(aa, bound),
                           ((by - ab * bound) / bb.clamp_min(tiny)).clamp(0, 1)))
        candidates.append((((ay - ab * bound) / aa.clamp_min(tiny)).clamp(0, 1),
                           torch.full_like(aa, bound)))
    d, s = (torch.stack(v) for v in zip(*candidates, strict=True))  # (5, 3) each
    value = aa * d * d + 2 * ab * d * s + bb * s * s - 2 * (ay * d + by * s)
    inside = (free[0] >= 0) & (free[0] <= 1) & (free[1] >= 0) & (free[1] <= 1)
    value[0] = torch.where(inside, value[0], torch.full_like(value[0], math.inf))
    best = value.argmin(0, keepdim=True)
    return d.gather(0, best)[0], s.gather(0, best)[0]


def _residual(photos: tuple[Tensor, Tensor], fit: SVBRDF, positions: tuple[Position, Position],
              gains: tuple[float, float], lamp: float) -> Residual:
    """How the re-renderings of the constant ``fit`` ``(1, C, 1, 1)`` from ``positions``,
    times ``gains`` and clipped, miss ``photos`` ``(3, H, W)`` each, gamma-encoded;
    :data:`BAND` rows at a time (memory)."""
    _, h, w = photos[0].shape
    sq, steps, cross = [0.0, 0.0], [0.0, 0.0], 0.0
    sums = [0.0, 0.0]
    for top in range(0, h, BAND):
        rows = min(BAND, h - top)
        x = pixel_grid(rows, w, photos[0].dtype, photos[0].device, torch.tensor([[top, 0, h, w]]))
        errors = []
        for k, (photo, position, gain) in enumerate(zip(photos, positions, gains, strict=True)):
            band = shade(x, fit.n, fit.d, fit.r, fit.s, position, position, lamp) * gain
            e = (band.clamp(0, 1)[0].pow(1 / GAMMA)
                 - photo[:, top:top + rows].clamp(0, 1).pow(1 / GAMMA)).double()
            sq[k] += float(e.pow(2).sum())
            sums[k] += float(e.sum())
            steps[k] += float((e[..., 1:] - e[..., :-1]).pow(2).sum())
            errors.append(e)
        cross += float((errors[0] * errors[1]).sum())
    n, n_steps = photos[0].numel(), photos[0][..., 1:].numel()
    mean_sq = [v / n for v in sq]
    means = [v / n for v in sums]
    noise = [math.sqrt(v / n_steps / 2) for v in steps]
    var = [max(m2 - m * m, 1e-30) for m2, m in zip(mean_sq, means, strict=True)]
    covariance = cross / n - means[0] * means[1]
    structured = max(math.sqrt(max(m2 - nz * nz, 0.0))
                     for m2, nz in zip(mean_sq, noise, strict=True))
    return Residual(math.sqrt(max(mean_sq)), max(noise), structured,
                    math.sqrt(abs(covariance)), covariance / math.sqrt(var[0] * var[1]))


def _points(h: int, w: int, rows: Tensor, cols: Tensor, device: torch.device) -> Tensor:
    """Sample-plane points of the pixels ``rows`` x ``cols`` of an ``h`` x ``w`` photo,
    ``(1, 3, len(rows), len(cols))`` float64."""
    ys, xs = grid_coords(h, w)
    y, x = ys[0, rows].view(-1, 1), xs[0, cols].view(1, -1)
    y, x = torch.broadcast_tensors(y, x)
    return torch.stack([x, y, torch.zeros_like(x)])[None].to(device)


def _pixels(near: Tensor, far: Tensor, threshold: float, exposure_ratio: float) -> _Pixels:
    """The :class:`_Pixels` of one capture pair ``(3, H, W)``: a grid of about
    :data:`FIT_SIDE` squared pixels, float64."""
    _, h, w = near.shape
    step = max(1, math.ceil(max(h, w) / FIT_SIDE))
    rows, cols = torch.arange(0, h, step), torch.arange(0, w, step)
    sub = [t[:, rows[:, None], cols[None, :]].clamp(0, 1).double() for t in (near, far)]
    # the far photo is fitted at the near's exposure, its errors weighed as its own
    # encoded values' are
    weights = tuple(_weights(t) * (t < threshold) / gain ** 2
                    for t, gain in zip(sub, (1.0, exposure_ratio), strict=True))
    return _Pixels(_points(h, w, rows, cols, near.device), (sub[0], sub[1] * exposure_ratio),
                   weights)


def _highlight_centre(photo: Tensor, x: Tensor) -> Tensor:
    """Where the flash's foot is over ``photo`` ``(3, h, w)`` seen at points ``x``
    ``(1, 3, h, w)``: the centroid of its brightest percent of pixels, ``(2,)``."""
    grey = photo.mean(0).flatten()
    top = grey >= torch.quantile(grey.float(), 0.99).to(grey)
    return x[0, :2].flatten(1)[:, top].mean(1)


def radial_deviation(photo: Tensor) -> float:
    """How far a photo ``(3, H, W)`` (linear) is from a uniform flat sample's: the median
    absolute deviation of its encoded values from their radial profile about the
    highlight, in rings one pixel wide (on a grid of at most :data:`RADIAL_SIDE` squared
    pixels)."""
    _, h, w = photo.shape
    step = max(1, math.ceil(max(h, w) / RADIAL_SIDE))
    rows, cols = torch.arange(0, h, step), torch.arange(0, w, step)
    q = photo[:, rows[:, None], cols[None, :]].clamp(0, 1).pow(1 / GAMMA).double()
    x = _points(h, w, rows, cols, q.device)
    offset = x[0, :2] - _highlight_centre(q, x).view(2, 1, 1)
    pitch = 2 * step / max(w - 1, 1)  # sample units per (subset) pixel (CONVENTIONS section 1)
    ring = (offset.pow(2).sum(0).sqrt() / pitch).round().long().flatten()
    count = torch.bincount(ring).clamp_min(1)
    flat = q.flatten(1)
    profile = torch.stack([torch.bincount(ring, weights=c) for c in flat]) / count
    return float((flat - profile[:, ring]).abs().median())


def radially_uniform(photo: Tensor) -> bool:
    """Whether a photo ``(3, H, W)`` could be of a uniform flat sample: its
    :func:`radial_deviation` is at most :data:`MAX_RADIAL`."""
    return radial_deviation(photo) <= MAX_RADIAL


def _fit(px: _Pixels, start: tuple[Tensor, Tensor], lamp: float
         ) -> tuple[float, Tensor, Tensor, tuple[Position, Position]]:
    """The roughness on a grid at the ``start`` positions ``(3,)`` each, then it and the
    positions by L-BFGS: r, d ``(3,)``, s ``(3,)``, the near and far positions."""
    grid = torch.logspace(math.log10(ROUGHNESS_FLOOR), 0, ROUGHNESS_GRID, dtype=torch.float64,
                          device=px.x.device)
    costs = torch.tensor([float(px.solve(r, start, lamp)[2]) for r in grid])
    params = torch.cat([grid[int(costs.argmin())].log().view(1), *start]).requires_grad_(True)
    opt = torch.optim.LBFGS([params], max_iter=LBFGS_STEPS, line_search_fn="strong_wolfe",
                            tolerance_change=1e-12)
    scale = 1 / max(float(costs.max()), 1e-30)  # L-BFGS' tolerances are absolute

    def unpack(p: Tensor) -> tuple[Tensor, tuple[Tensor, Tensor]]:
        return p[0].exp().clamp(ROUGHNESS_FLOOR, 1), (p[1:4], p[4:7])

    def closure() -> Tensor:
        opt.zero_grad()
        cost = px.solve(*unpack(params), lamp)[2] * scale
        cost.backward()
        return cost

    opt.step(closure)
    with torch.no_grad():
        r, positions = unpack(params.detach())
        d, s, _ = px.solve(r, positions, lamp)
    near_p, far_p = (tuple(p.tolist()) for p in positions)
    return float(r), d, s, (near_p, far_p)


def _rank(fit: UniformFit) -> tuple[bool, float]:
    """Restarts' order: an explained fit first, then the smaller RMSE (NaN last)."""
    rmse = fit.residual.rmse
    return not fit.uniform, rmse if math.isfinite(rmse) else math.inf


def fit_uniform(near: Tensor, far: Tensor, h_near: float, h_far: float, threshold: float,
                exposure_ratio: float = 1.0, lamp: float = DEFAULT_LAMP_INTENSITY,
                pretest: bool = True) -> list[UniformFit | None]:
    """The best constant material of each capture pair ``(B, 3, H, W)`` (linear; values
    past [0, 1] are read clamped; ``exposure_ratio`` near exposure / far exposure), one
    :class:`UniformFit`
    per image, or ``None`` where a photo is not :func:`radially_uniform` (no fit is run;
    ``pretest=False`` fits every pair, to measure the gate) or the captures are under
    :data:`MIN_SIDE` px on a side.

    The colours, the roughness and both flash positions (from above each photo's
    highlight, ``h_near`` and ``h_far`` high; then from :data:`RESTARTS` times the near
    height while the photos are not explained) are fitted on a grid of about
    :data:`FIT_SIDE` squared pixels, over the values under ``threshold`` (clipped ones
    only bound the truth); the residual is measured on every pixel of both photos,
    clipped ones included.
    """
    fits: list[UniformFit | None] = []
    small = min(near.shape[-2:]) < MIN_SIDE
    for i in range(near.shape[0]):
        if small or (pretest and not (radially_uniform(near[i]) and radially_uniform(far[i]))):
            fits.append(None)
            continue
        px = _pixels(near[i], far[i], threshold, exposure_ratio)
        feet = [_highlight_centre(photo, px.x) for photo in px.photos]
        best: UniformFit | None = None
        for factor in (1.0, *RESTARTS):
            start = tuple(torch.cat([foot, foot.new_tensor([h])])
                          for foot, h in zip(feet, (h_near * factor, h_far), strict=True))
            r, d, s, positions = _fit(px, start, lamp)
            maps = SVBRDF.constant(d=tuple(d.tolist()), r=r, s=tuple(s.tolist()), size=1,
                                   dtype=near.dtype, device=near.device)
            residual = _residual((near[i], far[i]), maps, positions, (1.0, 1 / exposure_ratio),
                                 lamp)
            fit = UniformFit(tuple(d.tolist()), r, tuple(s.tolist()), positions, residual)
            best = fit if best is None or _rank(fit) < _rank(best) else best
            if best.uniform:
                break
        fits.append(best)
    return fits
