"""A uniform sample recognised from its photos and given the constant that explains them
(nfp.learn.uniform; infer.fill=uniform)."""

from __future__ import annotations

import math

import pytest
import torch

from nfp.app.loading import compose_config
from nfp.learn.data import quantize
from nfp.learn.inference import estimate
from nfp.learn.model import build_model
from nfp.learn.uniform import (
    MAX_RESIDUAL,
    MAX_SHARED,
    _lobes,
    _points,
    fit_uniform,
    radially_uniform,
)
from nfp.physics.render import colocated, pixel_grid, shade
from nfp.physics.svbrdf import SVBRDF

H_NEAR, H_FAR, THRESHOLD = 2.414, 10.0, 0.95
QUANTISATION = 1 / 255 / math.sqrt(12)  # RMS of 8-bit rounding in the encoded values


def photos(m: SVBRDF, near: tuple[float, float, float] = (0.0, 0.0, H_NEAR),
           far: tuple[float, float, float] = (0.0, 0.0, H_FAR)) -> tuple[torch.Tensor, ...]:
    """8-bit captures ``(1, 3, H, W)`` of ``m`` with the flash at ``near`` and ``far``."""
    return tuple(quantize(colocated(m, p), 2.2, 8) for p in (near, far))


def ringed(size: int) -> SVBRDF:
    """A flat sample whose diffuse albedo rings about the centre (0.3 to 0.5, four
    periods out to the edge): radially symmetric like a uniform sample's photo, and no
    constant seen from any height explains it."""
    m = SVBRDF.constant(d=0.4, r=0.3, s=0.04, size=size)
    rho = pixel_grid(size, size)[0, :2].pow(2).sum(0).sqrt()
    d = 0.4 + 0.1 * torch.cos(2 * math.pi * 4 * rho / math.sqrt(2))
    return SVBRDF(m.n, d.expand(1, 3, size, size).clone(), m.r, m.s)


def test_shade_at_the_sample_centre_is_the_closed_form():
    """CONVENTIONS section 3: below the co-located flash at (0, 0, h) on a flat sample,
    I = E (d / pi + s / (4 pi alpha^2)) / h^2; and at the pixel grid shade is render."""
    d, r, s, h = torch.tensor([0.3, 0.2, 0.1]), 0.25, torch.tensor([0.04, 0.5, 0.9]), 3.0
    x, n = torch.zeros(1, 3, 1, 1), torch.tensor([0.0, 0.0, 1.0]).view(1, 3, 1, 1)
    got = shade(x, n, d.view(1, 3, 1, 1), torch.full((1, 1, 1, 1), r), s.view(1, 3, 1, 1),
                (0.0, 0.0, h), (0.0, 0.0, h), 16.0)
    alpha = r * r
    fresnel = s + (1 - s) * 2 ** (-5.55473 - 6.98316)  # Schlick's at v.h = 1
    want = 16.0 * (d / math.pi + fresnel / (4 * math.pi * alpha**2)) / h**2
    assert torch.allclose(got.flatten(), want, rtol=1e-5)
    m = SVBRDF.constant(d=(0.3, 0.2, 0.1), r=0.25, s=0.5, size=16)
    assert torch.allclose(shade(pixel_grid(16, 16), m.n, m.d, m.r, m.s, (0.1, 0.2, 3.0),
                                (0.1, 0.2, 3.0)), colocated(m, (0.1, 0.2, 3.0)))


def test_the_capture_is_linear_in_the_colours_at_a_given_roughness():
    """The decomposition the fit rests on: I = A d + (B - C) s + C, per channel."""
    x = _points(24, 24, torch.arange(24), torch.arange(24), torch.device("cpu"))
    pos = torch.tensor([0.2, -0.1, 2.5], dtype=torch.float64)
    a, b, c = _lobes(x, pos, torch.tensor(0.3, dtype=torch.float64), 16.0)
    d, s = (0.6, 0.3, 0.1), (0.04, 0.5, 0.9)
    m = SVBRDF.constant(d=d, r=0.3, s=s, size=24, dtype=torch.float64)
    want = colocated(m, tuple(pos.tolist()))[0]
    for ch in range(3):
        assert torch.allclose(a * d[ch] + (b - c) * s[ch] + c, want[ch], rtol=1e-9)


@pytest.mark.parametrize(("d", "r", "s"), [((0.5, 0.2, 0.1), 0.2, 0.04), (0.05, 0.4, 0.9),
                                           (0.5, 0.15, 0.04)])
def test_a_constant_material_is_fitted_to_its_quantisation(d, r, s):
    near, far = photos(SVBRDF.constant(d=d, r=r, s=s, size=64))
    (fit,) = fit_uniform(near, far, H_NEAR, H_FAR, THRESHOLD)
    assert fit is not None and fit.uniform
    assert fit.residual.rmse < 1.5 * QUANTISATION
    assert torch.allclose(torch.tensor(fit.d), torch.tensor(d).expand(3), atol=0.005)
    assert fit.r == pytest.approx(r, abs=0.005)
    assert torch.allclose(torch.tensor(fit.s), torch.tensor(s).expand(3), atol=0.005)
    for got, want in zip(fit.positions, (H_NEAR, H_FAR), strict=True):
        assert torch.allclose(torch.tensor(got), torch.tensor([0.0, 0.0, want]), atol=0.03)


def test_hand_held_flash_positions_are_fitted_with_the_material():
    """Offsets of a hand-held shot (CONVENTIONS section 5), the near one 0.5 below its
    height; a grey of a capture's far exposure a quarter of the near's."""
    near_p, far_p = (0.25, -0.15, H_NEAR - 0.5), (-0.1, 0.2, H_FAR + 0.8)
    near, far = photos(SVBRDF.constant(d=(0.1, 0.3, 0.5), r=0.25, s=0.04, size=64), near_p,
                       far_p)
    (fit,) = fit_uniform(near, quantize(far / 4, 2.2, 8), H_NEAR, H_FAR, THRESHOLD,
                         exposure_ratio=4.0)
    assert fit is not None and fit.uniform
    assert torch.allclose(torch.tensor(fit.d), torch.tensor([0.1, 0.3, 0.5]), atol=0.01)
    assert fit.r == pytest.approx(0.25, abs=0.01)
    for got, want in zip(fit.positions, (near_p, far_p), strict=True):
        assert torch.allclose(torch.tensor(got[:2]), torch.tensor(want[:2]), atol=0.02)
        assert got[2] == pytest.approx(want[2], rel=0.02)


def test_a_textured_photo_is_refused_without_a_fit():
    m = SVBRDF.constant(d=0.4, r=0.3, s=0.04, size=64)
    stripes = 0.4 + 0.2 * (torch.arange(64) // 8 % 2).float()
    m = SVBRDF(m.n, stripes.view(1, 1, 1, 64).expand(1, 3, 64, 64).clone(), m.r, m.s)
    near, far = photos(m)
    assert not radially_uniform(near[0])
    assert fit_uniform(near, far, H_NEAR, H_FAR, THRESHOLD) == [None]
    (fit,) = fit_uniform(near, far, H_NEAR, H_FAR, THRESHOLD, pretest=False)
    assert not fit.uniform and fit.residual.structured > MAX_RESIDUAL


def test_a_radially_symmetric_sample_that_is_not_constant_is_fitted_and_refused():
    near, far = photos(ringed(64))
    assert radially_uniform(near[0]) and radially_uniform(far[0])
    (fit,) = fit_uniform(near, far, H_NEAR, H_FAR, THRESHOLD)
    assert fit is not None and not fit.uniform and fit.residual.structured > MAX_RESIDUAL


def noisy(clean: torch.Tensor, sigma: float, gen: torch.Generator) -> torch.Tensor:
    """An 8-bit capture of linear ``clean`` with N(0, sigma^2) noise added."""
    return quantize((clean + sigma * torch.randn(clean.shape, generator=gen)).clamp(0, 1),
                    2.2, 8)


@pytest.mark.parametrize("sigma", [0.0, 0.003, 0.004])
def test_image_noise_is_told_from_a_fine_grain_by_what_the_two_photos_share(sigma):
    """Past the quantisation, a residual is noise when it is white and the two photos miss
    the constant independently; a grain of the sample itself is in both at the same pixels,
    whatever noise is added to the far photo."""
    gen = torch.Generator().manual_seed(0)
    m = SVBRDF.constant(d=0.4, r=0.3, s=0.04, size=64)
    near, far = (colocated(m, (0.0, 0.0, h)) for h in (H_NEAR, H_FAR))
    (fit,) = fit_uniform(quantize(near, 2.2, 8), noisy(far, max(sigma, 0.004), gen), H_NEAR,
                         H_FAR, THRESHOLD)
    assert fit.residual.rmse > MAX_RESIDUAL and fit.uniform
    assert fit.residual.shared < MAX_SHARED / 4
    assert torch.allclose(torch.tensor(fit.d), torch.tensor(0.4).expand(3), atol=0.005)
    grain = 0.4 * (1 + 0.03 * torch.randn(1, 1, 64, 64, generator=gen))
    grained = SVBRDF(m.n, grain.expand(1, 3, 64, 64).clone(), m.r, m.s)
    near, far = (colocated(grained, (0.0, 0.0, h)) for h in (H_NEAR, H_FAR))
    (fit,) = fit_uniform(quantize(near, 2.2, 8), noisy(far, sigma, gen), H_NEAR, H_FAR,
                         THRESHOLD, pretest=False)
    assert fit.residual.rmse > MAX_RESIDUAL and fit.residual.structured <= MAX_RESIDUAL
    assert fit.residual.shared > MAX_SHARED and not fit.uniform


def test_colours_outside_the_unit_square_are_the_bounded_optimum():
    """A colour the unconstrained least squares puts below 0 is held at 0 and the other
    solved again, not merely clamped (the brute-force optimum over the square)."""
    from nfp.learn.uniform import _box_minimum

    gen = torch.Generator().manual_seed(1)
    grid = torch.linspace(0, 1, 401, dtype=torch.float64)
    d_grid, s_grid = torch.meshgrid(grid, grid, indexing="ij")
    for _ in range(50):
        m = torch.randn(2, 2, generator=gen, dtype=torch.float64)
        q = m @ m.T + 1e-3 * torch.eye(2, dtype=torch.float64)
        lin = 2 * torch.randn(2, generator=gen, dtype=torch.float64)
        args = (q[0, 0], q[0, 1], q[1, 1], lin[0], lin[1])
        d, s = _box_minimum(*(a.view(1) for a in args))

        def value(d, s, args=args):
            aa, ab, bb, ay, by = args
            return aa * d * d + 2 * ab * d * s + bb * s * s - 2 * (ay * d + by * s)

        assert 0 <= float(d) <= 1 and 0 <= float(s) <= 1
        assert float(value(d, s)) <= float(value(d_grid, s_grid).min()) + 1e-9


def test_a_near_shot_half_its_height_is_found_by_a_restart(monkeypatch):
    """From the nominal start the fit of this hand-held pair settles wrong; the restart at
    0.6 x the near height finds the shots."""
    import nfp.learn.uniform as uniform

    near_p, far_p = (0.31, -0.06, 1.21), (-0.02, -0.04, 9.12)
    pair = photos(SVBRDF.constant(d=0.3, r=0.3, s=0.04, size=64), near_p, far_p)
    (fit,) = fit_uniform(*pair, H_NEAR, H_FAR, THRESHOLD)
    assert fit.uniform and fit.positions[0][2] == pytest.approx(1.21, rel=0.02)
    monkeypatch.setattr(uniform, "RESTARTS", ())
    (first,) = fit_uniform(*pair, H_NEAR, H_FAR, THRESHOLD)
    assert not first.uniform


def test_a_capture_under_sixteen_pixels_is_not_fitted():
    near, far = photos(SVBRDF.constant(d=0.3, r=0.3, s=0.04, size=15))
    assert fit_uniform(near, far, H_NEAR, H_FAR, THRESHOLD, pretest=False) == [None]
    near, far = photos(SVBRDF.constant(d=0.3, r=0.3, s=0.04, size=16))
    assert fit_uniform(near, far, H_NEAR, H_FAR, THRESHOLD, pretest=False)[0] is not None


def test_a_non_square_capture_is_fitted():
    """A 48 x 64 capture frames the sample square like a square one (CONVENTIONS section 1)."""
    one = SVBRDF.constant(d=0.3, r=0.3, s=0.04, size=1)
    m = SVBRDF(*(t.expand(-1, -1, 48, 64).contiguous() for t in one.maps().values()))
    near, far = photos(m)
    (fit,) = fit_uniform(near, far, H_NEAR, H_FAR, THRESHOLD)
    assert fit is not None and fit.uniform
    assert fit.r == pytest.approx(0.3, abs=0.005)
    assert fit.svbrdf(48, 64).d.shape == (1, 3, 48, 64)


def test_estimate_gives_the_constant_only_to_the_photos_it_explains():
    """A batch of a constant and a radially varying sample: the first gets the fitted
    constant's maps, the second the network's (the same as infer.fill=clipped)."""
    torch.manual_seed(0)
    model = build_model(compose_config(["denoiser=none"]))
    constant = SVBRDF.constant(d=(0.5, 0.2, 0.1), r=0.2, s=0.04, size=64)
    pairs = [photos(constant), photos(ringed(64))]
    near, far = (torch.cat([p[k] for p in pairs]) for k in (0, 1))
    got = estimate(model, near, far, H_NEAR, H_FAR, fill="uniform")
    plain = estimate(model, near, far, H_NEAR, H_FAR, fill="clipped")
    first, second = got.uniform
    assert first.uniform and not second.uniform
    for key, value in first.svbrdf(64, 64).maps().items():
        assert torch.allclose(got.svbrdf.maps()[key][0], value[0], atol=1e-6), key
        assert torch.equal(got.svbrdf.maps()[key][1], plain.svbrdf.maps()[key][1]), key
    assert plain.uniform is None
    # the constant's highlight clips in the near photo; the fill changed nothing there
    assert plain.recoloured[0].any() and not got.recoloured[0].any()
    assert torch.equal(got.recoloured[1], plain.recoloured[1])


def test_the_gate_benchmark_pictures_a_constant_as_explained():
    from tests.benchmark_scripts import load_script

    near, far = photos(SVBRDF.constant(d=0.3, r=0.3, s=0.04, size=32))
    row = load_script("uniform_gate").picture_row(near[0], far[0], H_NEAR, H_FAR)
    assert row.shape == (3, 32, 6 * 32)
    assert float(row.min()) >= 0 and float(row.max()) <= 1
    # 10x the differences: within the quantisation for a constant, a textured pair shows
    assert float(row[..., 64:96].max()) < 0.1 and float(row[..., 160:].max()) < 0.1
    stripes = SVBRDF(*(t.clone() for t in SVBRDF.constant(d=0.3, r=0.3, s=0.04,
                                                          size=32).maps().values()))
    stripes.d[..., ::4] = 0.6
    near, far = photos(stripes)
    row = load_script("uniform_gate").picture_row(near[0], far[0], H_NEAR, H_FAR)
    assert float(row[..., 64:96].max()) > 0.5
