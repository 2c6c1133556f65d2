"""Physics tests of the renderer (CONVENTIONS section 3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from nfp.physics.render import (
    capture,
    capture_pair,
    cook_torrance,
    from_ldr,
    ggx_alpha,
    ggx_distribution,
    pixel_grid,
    render,
    to_ldr,
)
from nfp.physics.svbrdf import SVBRDF, normalize
from tests.physics.numpy_renderer import render_flat

# Schlick at v.h = 1 is s + (1 - s) 2^-12.53789, not exactly s.
SCHLICK_1 = 2.0 ** (-5.55473 - 6.98316)


def test_pixel_grid_convention():
    g = pixel_grid(5, 5)
    assert g.shape == (1, 3, 5, 5)
    assert g[0, :, 0, 0].tolist() == [-1.0, 1.0, 0.0]  # top-left is (-1, +1)
    assert g[0, :, 4, 4].tolist() == [1.0, -1.0, 0.0]
    assert g[0, :, 2, 2].tolist() == [0.0, 0.0, 0.0]


@pytest.mark.parametrize("h", [2.414, 4.0, 10.0])
@pytest.mark.parametrize("r", [0.05, 0.3, 0.8])
def test_closed_form_centre(h, r):
    d, s = torch.tensor([0.5, 0.3, 0.1]), torch.tensor([0.04, 0.5, 0.9])
    m = SVBRDF.constant(tuple(d.tolist()), r, tuple(s.tolist()), 65, dtype=torch.float64)
    img = capture(m, h)
    alpha = max(r, 0.05) ** 2
    f_c = s.double() + (1 - s.double()) * SCHLICK_1
    want = 16 * (d.double() / math.pi + f_c / (4 * math.pi * alpha**2)) / h**2
    torch.testing.assert_close(img[0, :, 32, 32], want, rtol=1e-10, atol=0)
    # The CONVENTIONS anchor with F = s holds to the Schlick residual (< 0.5%).
    approx = 16 * (d.double() / math.pi + s.double() / (4 * math.pi * alpha**2)) / h**2
    assert ((img[0, :, 32, 32] - approx).abs() / approx).max() < 5e-3


def test_matches_independent_renderer():
    d, r, s = (0.6, 0.4, 0.2), 0.35, (0.04, 0.04, 0.04)
    m = SVBRDF.constant(d, r, s, 33, dtype=torch.float64)
    for h in (2.414, 10.0):
        ours = capture(m, h)[0].numpy()
        np.testing.assert_allclose(ours, render_flat(d, r, s, 33, h), rtol=1e-10)


@pytest.mark.parametrize("r", [0.2, 0.35, 0.5, 0.75, 1.0])
def test_ggx_normalisation(r):
    """Integral of D(h) (n.h) over the hemisphere is 1."""
    alpha = ggx_alpha(torch.tensor(r, dtype=torch.float64))
    # t = cos^2(theta): the integral is pi * int_0^1 D(sqrt t) dt; dense near t = 1.
    u = torch.linspace(0, 1, 400_001, dtype=torch.float64)
    t = 1 - (1 - u) ** 4
    vals = ggx_distribution(torch.sqrt(t), alpha)
    integral = math.pi * torch.trapezoid(vals, t)
    assert abs(float(integral) - 1) < 1e-3


def _random_dirs(n: int, gen: torch.Generator) -> torch.Tensor:
    v = torch.randn(n, 3, 1, 1, generator=gen, dtype=torch.float64)
    v[:, 2] = v[:, 2].abs() + 0.05
    return normalize(v)


def test_helmholtz_reciprocity():
    gen = torch.Generator().manual_seed(0)
    n_items = 64
    n = _random_dirs(n_items, gen)
    n = normalize(n + torch.tensor([0, 0, 2.0], dtype=torch.float64).view(1, 3, 1, 1))
    l, v = _random_dirs(n_items, gen), _random_dirs(n_items, gen)
    d = torch.rand(n_items, 3, 1, 1, generator=gen, dtype=torch.float64)
    s = torch.rand(n_items, 3, 1, 1, generator=gen, dtype=torch.float64)
    r = torch.rand(n_items, 1, 1, 1, generator=gen, dtype=torch.float64)
    f_lv = cook_torrance(n, d, r, s, l, v)
    f_vl = cook_torrance(n, d, r, s, v, l)
    torch.testing.assert_close(f_lv, f_vl, rtol=1e-12, atol=0)
    assert (f_lv > 0).all()


def test_energy_bound_white_furnace():
    """A white (s = 1) specular lobe without diffuse reflects no more than it receives."""
    gen = torch.Generator().manual_seed(1)
    m = 200_000
    # Uniform hemisphere directions for l; fixed view along the normal.
    u1, u2 = torch.rand(m, generator=gen, dtype=torch.float64), torch.rand(m, generator=gen,
                                                                             dtype=torch.float64)
    z = u1
    rr = torch.sqrt(1 - z**2)
    l = torch.stack([rr * torch.cos(2 * math.pi * u2), rr * torch.sin(2 * math.pi * u2), z])
    l = l.T.reshape(m, 3, 1, 1)
    v = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).view(1, 3, 1, 1).expand(m, 3, 1, 1)
    n = v.clone()
    ones = torch.ones(m, 3, 1, 1, dtype=torch.float64)
    for r in (0.3, 0.6, 1.0):
        rough = torch.full((m, 1, 1, 1), r, dtype=torch.float64)
        f = cook_torrance(n, 0 * ones, rough, ones, l, v)[:, 0, 0, 0]
        albedo = float((f * z).mean() * 2 * math.pi)  # int f cos dw, uniform pdf 1/(2 pi)
        assert 0.2 < albedo <= 1.0 + 0.02, (r, albedo)


def test_gradcheck_float64():
    gen = torch.Generator().manual_seed(2)
    size = 4
    n = normalize(torch.randn(1, 3, size, size, generator=gen, dtype=torch.float64)
                  + torch.tensor([0, 0, 3.0], dtype=torch.float64).view(1, 3, 1, 1))
    d = torch.rand(1, 3, size, size, generator=gen, dtype=torch.float64) * 0.8 + 0.1
    r = torch.rand(1, 1, size, size, generator=gen, dtype=torch.float64) * 0.7 + 0.2
    s = torch.rand(1, 3, size, size, generator=gen, dtype=torch.float64) * 0.8 + 0.1
    light = torch.tensor([[0.3, -0.2, 2.5]], dtype=torch.float64, requires_grad=True)
    cam = torch.tensor([[-0.1, 0.4, 3.0]], dtype=torch.float64)
    for t in (n, d, r, s):
        t.requires_grad_(True)

    def f(n, d, r, s, light):
        return render(SVBRDF(n, d, r, s), light, cam)

    assert torch.autograd.gradcheck(f, (n, d, r, s, light), eps=1e-6, atol=1e-5)


def test_batched_positions_per_item():
    m = SVBRDF.cat([SVBRDF.constant(0.5, 0.4, 0.04, 16), SVBRDF.constant(0.5, 0.4, 0.04, 16)])
    pos = torch.tensor([[0.0, 0.0, 2.414], [0.0, 0.0, 10.0]])
    both = render(m, pos, pos)
    torch.testing.assert_close(both[0:1], capture(m[0], 2.414))
    torch.testing.assert_close(both[1:2], capture(m[1], 10.0))
    with pytest.raises(ValueError, match="positions"):
        render(m, torch.zeros(3, 3), pos)


def test_capture_pair_and_ldr():
    m = SVBRDF.constant(0.5, 0.3, 0.04, 32)
    near, far = capture_pair(m, 2.414, 10.0)
    assert near.shape == far.shape == (1, 3, 32, 32)
    assert near.mean() > far.mean() * 5  # the far image is dark (1/h^2)
    ldr = to_ldr(near)
    assert ldr.max() <= 1 and ldr.min() >= 0
    torch.testing.assert_close(from_ldr(ldr), near.clamp(0, 1), rtol=1e-5, atol=1e-6)


def test_runs_on_float32_and_cuda_if_available():
    m = SVBRDF.constant(0.5, 0.3, 0.04, 8)
    assert capture(m, 3.0).dtype == torch.float32
    if torch.cuda.is_available():
        torch.testing.assert_close(capture(m.to("cuda"), 3.0).cpu(), capture(m, 3.0))


def test_crop_keeps_the_geometry_of_its_place_in_the_sample():
    """Rendering a crop with its window == cropping the render of the whole sample, per
    batch item (each item its own window); a window that does not fit is refused."""
    gen = torch.Generator().manual_seed(2)
    full = SVBRDF(normalize(torch.randn(1, 3, 24, 24, generator=gen) * 0.2
                            + torch.tensor([0, 0, 1.0]).view(1, 3, 1, 1)),
                  torch.rand(1, 3, 24, 24, generator=gen), torch.rand(1, 1, 24, 24, generator=gen),
                  torch.rand(1, 3, 24, 24, generator=gen) * 0.5)
    whole = render(full, (0.3, -0.2, 2.0), (0.0, 0.1, 3.0))
    crops = torch.tensor([[0, 0, 24, 24], [5, 11, 24, 24]])
    maps = [full.crop(int(t), int(lf), 8) for t, lf in crops[:, :2].tolist()]
    both = SVBRDF(*(torch.cat([getattr(m, k) for m in maps]) for k in "ndrs"))
    got = render(both, (0.3, -0.2, 2.0), (0.0, 0.1, 3.0), crop=crops)
    for i, (t, lf) in enumerate(crops[:, :2].tolist()):
        torch.testing.assert_close(got[i], whole[0, :, t : t + 8, lf : lf + 8])
    with pytest.raises(ValueError, match="does not fit"):
        pixel_grid(8, 8, crop=torch.tensor([[20, 0, 24, 24]]))
