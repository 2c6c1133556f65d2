"""Differentiable Cook-Torrance/GGX point-light renderer (CONVENTIONS sections 1 and 3).

All functions are batched torch, differentiable, dtype- and device-agnostic. Surface
points are the pixel grid of the sample square on z = 0; a light or camera position is
given per batch item.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from nfp.errors import ConfigError
from nfp.physics.svbrdf import SVBRDF, normalize

ROUGHNESS_FLOOR = 0.05
DOT_EPS = 1e-12
DEFAULT_LAMP_INTENSITY = 16.0


def grid_coords(
    height: int, width: int, crop: Tensor | None = None, grid: str = "convention"
) -> tuple[Tensor, Tensor]:
    """Sample-plane coordinates of the pixel rows and columns, ``(B, H)`` and ``(B, W)``, float64.

    Args:
        crop: ``(B, 4)`` rows ``(top, left, full_h, full_w)``: each image is the crop at
            (top, left) of a full_h x full_w sample, so its pixels keep the geometry of
            their place in the whole sample. ``None`` is the whole sample (B = 1).
        grid: ``convention`` puts pixel (i, j) at x = -1 + 2j/(W-1), y = 1 - 2i/(H-1)
            (CONVENTIONS section 1); ``reference`` measures from pixel ((H-1)/2, (W-1)/2)
            in units of H/2 (W/2) pixels, as the authors' release does.
    """
    if crop is None:
        crop = torch.tensor([[0, 0, height, width]])
    crop = torch.as_tensor(crop)
    if crop.dim() != 2 or crop.shape[1] != 4:
        raise ValueError(f"crop must be (B, 4) rows (top, left, full_h, full_w), got "
                         f"{tuple(crop.shape)}")
    c = crop.to(torch.float64)
    top, left, full_h, full_w = (c[:, k : k + 1] for k in range(4))
    if ((top < 0) | (left < 0) | (top + height > full_h) | (left + width > full_w)).any():
        raise ValueError(f"a {height}x{width} crop does not fit its sample: {crop.tolist()}")
    rows = top + torch.arange(height, dtype=torch.float64)
    cols = left + torch.arange(width, dtype=torch.float64)
    if grid == "convention":
        return 1 - 2 * rows / (full_h - 1).clamp_min(1), -1 + 2 * cols / (full_w - 1).clamp_min(1)
    if grid == "reference":
        return (rows - (full_h - 1) / 2) / (full_h / 2), (cols - (full_w - 1) / 2) / (full_w / 2)
    raise ValueError(f"unknown pixel grid '{grid}' (expected convention or reference)")


def pixel_grid(
    height: int, width: int, dtype: torch.dtype = torch.float32,
    device: torch.device | str = "cpu", crop: Tensor | None = None,
) -> Tensor:
    """Surface positions of the pixel grid (z = 0), ``(B, 3, H, W)``; B = 1 without ``crop``.

    Pixel (i, j) of the whole sample sits at x = -1 + 2j/(W-1), y = 1 - 2i/(H-1) (end
    points included; row 0 is the top edge y = +1). ``crop`` (see :func:`grid_coords`)
    places each image at its window of a larger sample.
    """
    ys, xs = (t.to(dtype=dtype, device=device) for t in grid_coords(height, width, crop))
    b = ys.shape[0]
    y = ys.view(b, height, 1).expand(b, height, width)
    x = xs.view(b, 1, width).expand(b, height, width)
    return torch.stack([x, y, torch.zeros_like(x)], dim=1)


def _positions(p: Tensor | tuple[float, float, float], batch: int, like: Tensor) -> Tensor:
    """Light or camera positions as ``(B, 3, 1, 1)`` from ``(3,)``, ``(B, 3)`` or a tuple."""
    p = torch.as_tensor(p, dtype=like.dtype, device=like.device)
    if p.dim() == 1:
        p = p.unsqueeze(0).expand(batch, 3)
    if p.shape != (batch, 3):
        raise ValueError(f"positions must be (3,) or (B={batch}, 3), got {tuple(p.shape)}")
    return p.view(batch, 3, 1, 1)


def dot(a: Tensor, b: Tensor) -> Tensor:
    """Channel dot product clamped to at least ``DOT_EPS``, ``(B, 1, H, W)``."""
    return (a * b).sum(dim=1, keepdim=True).clamp_min(DOT_EPS)


def ggx_alpha(r: Tensor) -> Tensor:
    """GGX alpha = max(r, 0.05)^2."""
    return r.clamp_min(ROUGHNESS_FLOOR) ** 2


def ggx_distribution(n_dot_h: Tensor, alpha: Tensor) -> Tensor:
    """GGX normal distribution D = alpha^2 / (pi ((n.h)^2 (alpha^2 - 1) + 1)^2)."""
    a2 = alpha * alpha
    return a2 / (math.pi * (n_dot_h * n_dot_h * (a2 - 1) + 1) ** 2)


def smith_g1(c: Tensor, alpha: Tensor) -> Tensor:
    """Schlick-Smith G1(c) = c / (c (1 - k) + k), k = alpha / 2."""
    k = alpha / 2
    return c / (c * (1 - k) + k)


def fresnel_schlick(s: Tensor, v_dot_h: Tensor) -> Tensor:
    """UE4 Schlick Fresnel: s + (1 - s) 2^((-5.55473 v.h - 6.98316) v.h)."""
    return s + (1 - s) * torch.pow(2.0, (-5.55473 * v_dot_h - 6.98316) * v_dot_h)


def cook_torrance(
    n: Tensor, d: Tensor, r: Tensor, s: Tensor, l: Tensor, v: Tensor
) -> Tensor:
    """BRDF value f = d/pi + D G F / (4 (n.l)(n.v)).

    Args:
        n: unit normals ``(B, 3, H, W)``; d, s: ``(B, 3, H, W)``; r: ``(B, 1, H, W)``.
        l, v: unit light and view directions ``(B, 3, H, W)``.

    Returns:
        f, ``(B, 3, H, W)``.
    """
    h = normalize(l + v)
    n_l, n_v, n_h, v_h = dot(n, l), dot(n, v), dot(n, h), dot(v, h)
    alpha = ggx_alpha(r)
    spec = (
        ggx_distribution(n_h, alpha)
        * smith_g1(n_l, alpha)
        * smith_g1(n_v, alpha)
        * fresnel_schlick(s, v_h)
        / (4 * n_l * n_v)
    )
    return d / math.pi + spec


def render(
    svbrdf: SVBRDF,
    light_pos: Tensor | tuple[float, float, float],
    camera_pos: Tensor | tuple[float, float, float],
    lamp_intensity: float = DEFAULT_LAMP_INTENSITY,
    crop: Tensor | None = None,
) -> Tensor:
    """Linear radiance I = E f (n.l) / |p_l - x|^2 of a point light, not clipped.

    Args:
        svbrdf: maps ``(B, C, H, W)``.
        light_pos, camera_pos: ``(3,)`` or ``(B, 3)`` world positions.
        lamp_intensity: E.
        crop: ``(B, 4)`` windows of a larger sample the maps are crops of
            (:func:`grid_coords`); ``None``: the maps cover the whole sample.

    Returns:
        ``(B, 3, H, W)`` linear radiance.
    """
    _, h, w = svbrdf.shape
    x = pixel_grid(h, w, svbrdf.dtype, svbrdf.device, crop)
    return shade(x, svbrdf.n, svbrdf.d, svbrdf.r, svbrdf.s, light_pos, camera_pos,
                 lamp_intensity)


def shade(
    x: Tensor, n: Tensor, d: Tensor, r: Tensor, s: Tensor,
    light_pos: Tensor | tuple[float, float, float],
    camera_pos: Tensor | tuple[float, float, float],
    lamp_intensity: float = DEFAULT_LAMP_INTENSITY,
) -> Tensor:
    """:func:`render` at any surface points: linear radiance ``(B, C, H, W)``.

    Args:
        x: surface points ``(B, 3, H, W)`` (a pixel grid, or any subset of it laid out as
            an image; B = 1 serves every image); n: unit normals ``(B, 3, H, W)``; d, s:
            ``(B, C, H, W)`` with C = 3 or 1; r: ``(B, 1, H, W)`` (all broadcast).
        light_pos, camera_pos: ``(3,)`` or ``(B, 3)`` world positions.
    """
    b = max(x.shape[0], n.shape[0])  # a pixel grid (B = 1) serves every image
    to_light = _positions(light_pos, b, x) - x
    to_cam = _positions(camera_pos, b, x) - x
    dist2 = (to_light * to_light).sum(dim=1, keepdim=True)
    l, v = normalize(to_light), normalize(to_cam)
    return lamp_intensity * cook_torrance(n, d, r, s, l, v) * dot(n, l) / dist2


def colocated(
    svbrdf: SVBRDF,
    position: Tensor | tuple[float, float, float],
    lamp_intensity: float = DEFAULT_LAMP_INTENSITY,
    crop: Tensor | None = None,
) -> Tensor:
    """Render with the flash and the camera at the same ``position`` (``(3,)`` or ``(B, 3)``)."""
    return render(svbrdf, position, position, lamp_intensity, crop)


def capture(
    svbrdf: SVBRDF, distance: float, lamp_intensity: float = DEFAULT_LAMP_INTENSITY
) -> Tensor:
    """Ideal co-located capture from (0, 0, distance), linear and unclipped, ``(B, 3, H, W)``."""
    return colocated(svbrdf, (0.0, 0.0, float(distance)), lamp_intensity)


def capture_pair(
    svbrdf: SVBRDF, near: float, far: float, lamp_intensity: float = DEFAULT_LAMP_INTENSITY
) -> tuple[Tensor, Tensor]:
    """Ideal near- and far-field captures ``(B, 3, H, W)`` each, linear and unclipped."""
    return capture(svbrdf, near, lamp_intensity), capture(svbrdf, far, lamp_intensity)


def to_ldr(radiance: Tensor, gamma: float = 2.2) -> Tensor:
    """Captured LDR pixel values: clip to [0, 1], then gamma-encode."""
    return radiance.clamp(0, 1) ** (1.0 / gamma)


def from_ldr(pixels: Tensor, gamma: float = 2.2) -> Tensor:
    """Decode gamma-encoded LDR pixel values to linear: x^gamma."""
    return pixels.clamp(0, 1) ** gamma


def hemisphere_positions(
    n: int, distance: float, max_polar_deg: float, generator: torch.Generator
) -> Tensor:
    """``n`` points uniformly distributed (in solid angle) on the spherical cap of polar
    angle up to ``max_polar_deg`` around +z, at ``distance`` from the centre, ``(n, 3)``."""
    cos_max = math.cos(math.radians(max_polar_deg))
    u, v = torch.rand(n, generator=generator), torch.rand(n, generator=generator)
    cos_t = 1 - u * (1 - cos_max)
    sin_t = torch.sqrt((1 - cos_t**2).clamp_min(0))
    phi = 2 * math.pi * v
    return distance * torch.stack([sin_t * torch.cos(phi), sin_t * torch.sin(phi), cos_t], 1)


def validate_capture(near: float, far: float,
                     names: tuple[str, str] = ("capture.near", "capture.far")) -> None:
    """Refuse capture distances no capture can have: ``0 < near < far``, both finite.

    Every consumer of the distances (render, infer, train through :func:`nfp.app.runner.run`;
    :func:`nfp.learn.inference.estimate` for the API) calls this one check; the relation map
    divides by both distances and by ``cos_N - cos_F``, which is 0 when they are equal.

    Raises:
        ConfigError: naming both values (``names``: how the caller calls them).
    """
    n, f = float(near), float(far)
    if not (math.isfinite(n) and math.isfinite(f) and 0 < n < f):
        raise ConfigError(f"{names[0]}={n:g} and {names[1]}={f:g}: capture distances must "
                          f"satisfy 0 < {names[0]} < {names[1]} (the flash heights in "
                          "half-sample-widths; the near shot is the closer one)")
