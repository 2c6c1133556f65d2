"""Relation map tests (CONVENTIONS section 4), with captures from an independent renderer."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from nfp import registry
from nfp.errors import ConfigError, InputError
from nfp.physics.relation import estimate_kl, flat_cosines, log_flatten
from nfp.plugins import discover
from tests.physics.numpy_renderer import render_flat

discover()
N, H_N, H_F = 256, 2.414, 10.0
VARIANTS = ("paper", "reference", "exact", "none")


def flat_pair(d: float, r: float, s: float = 0.04, n: int = N) -> tuple[torch.Tensor, torch.Tensor]:
    """Clipped linear near/far captures ``(1, 3, n, n)`` of a flat uniform material."""
    near, far = (torch.from_numpy(render_flat((d,) * 3, r, (s,) * 3, n, h)).float()[None]
                 for h in (H_N, H_F))
    return near.clamp(0, 1), far.clamp(0, 1)


def extractor(name: str, **params):
    return registry.build("relation", {"name": name, **params})


def radius(n: int = N) -> np.ndarray:
    x = -1 + 2 * np.arange(n) / (n - 1)
    return np.sqrt(x[None, :] ** 2 + x[:, None] ** 2)


def median_change(name: str, d0: float, r: float) -> float:
    """Median relative change of R_M when the albedo is tripled, away from the centre
    and from saturated pixels."""
    ex = extractor(name, kl="nominal")
    a, b = ex(*flat_pair(d0, r), H_N, H_F), ex(*flat_pair(3 * d0, r), H_N, H_F)
    keep = (radius() > 0.2) & (a.mask[0, 0].numpy() == 0) & (b.mask[0, 0].numpy() == 0)
    assert keep.mean() > 0.5
    ratio = b.relation[0, 0].numpy()[keep] / a.relation[0, 0].numpy()[keep]
    return float(np.median(np.abs(ratio - 1)))


def test_exact_is_albedo_invariant():
    assert median_change("exact", 0.2, 0.5) < 1e-3


def test_paper_keeps_an_albedo_residual():
    # A mid-rough dielectric (r = 0.5, d 0.2 -> 0.6): Eq. 5's K_theta ignores the 1/r^2
    # falloff change, so about 30% of its R_M follows the albedo.
    assert 0.2 < median_change("paper", 0.2, 0.5) < 0.4


@pytest.mark.parametrize("name", ["paper", "exact"])
def test_relation_decreases_with_roughness(name):
    ring = np.abs(radius() - 0.6) < 0.01
    ex = extractor(name, kl="nominal")
    values = [float(ex(*flat_pair(0.3, r), H_N, H_F).relation[0, 0].numpy()[ring].mean())
              for r in np.linspace(0.3, 1.0, 8)]
    assert all(a > b for a, b in itertools.pairwise(values)), values


def test_exact_fully_rough_is_near_zero():
    ring = np.abs(radius() - 0.6) < 0.01
    ex = extractor("exact", kl="nominal")
    rough = ex(*flat_pair(0.5, 1.0), H_N, H_F).relation[0, 0].numpy()[ring].mean()
    glossy = ex(*flat_pair(0.5, 0.3), H_N, H_F).relation[0, 0].numpy()[ring].mean()
    assert rough < 1e-3 * glossy
    # ... while the paper's map keeps a diffuse residual there.
    paper = extractor("paper", kl="nominal")(*flat_pair(0.5, 1.0), H_N, H_F)
    assert paper.relation[0, 0].numpy()[ring].mean() > 100 * rough


def test_cosines_conjugate_form_matches_direct():
    cn, cf, diff = flat_cosines(64, 64, H_N, H_F, dtype=torch.float64)
    torch.testing.assert_close(diff, cf - cn, rtol=1e-9, atol=1e-15)
    assert cn[0, 0, 0, 0] == pytest.approx(H_N / np.sqrt(H_N**2 + 2))  # corner: rho^2 = 2
    _, _, diff32 = flat_cosines(256, 256, H_N, H_F)
    assert (diff32 >= 0).all() and diff32.flatten().argmin() in (127 * 256 + 127, 128 * 256 + 128)


def test_reference_grid_uses_half_size_units():
    cn, _, _ = flat_cosines(256, 256, H_N, H_F, grid="reference", dtype=torch.float64)
    rho = np.hypot(0.5, 0.5) / 128  # pixel (127, 127) is half a pixel from 127.5
    assert float(cn[0, 0, 127, 127]) == pytest.approx(H_N / np.sqrt(H_N**2 + rho**2))


def test_kl_modes():
    near, far = flat_pair(0.3, 0.4)
    nominal = (H_F / H_N) ** 2
    # Rendered centre pixel: exactly the nominal ratio (identical directions).
    # Pixel (127, 127) is half a pixel off the true centre: within 0.1% of nominal.
    assert float(estimate_kl(near, far, "centre", nominal)) == pytest.approx(nominal, rel=1e-3)
    assert float(estimate_kl(near, far, "nominal", nominal * 2)) == pytest.approx(nominal * 2)
    # A glossy sample saturates the near centre: the centre ratio is wrong, auto is not.
    near_g, far_g = flat_pair(0.3, 0.1)
    assert float(near_g[0, :, 127, 127].min()) == 1.0
    wrong = float(estimate_kl(near_g, far_g, "centre", nominal))
    assert abs(wrong / nominal - 1) > 0.5
    assert float(estimate_kl(near_g, far_g, "auto", nominal, window=1)) == pytest.approx(nominal)
    with pytest.raises(ConfigError, match="nominal, centre, auto"):
        estimate_kl(near, far, "middle", nominal)


def test_kl_centre_window_skips_saturated_pixels():
    near, far = flat_pair(0.3, 0.4)
    nominal = (H_F / H_N) ** 2
    near[:, :, 127, 127] = 1.0  # one blown pixel inside a 5 x 5 window
    k = float(estimate_kl(near, far, "centre", nominal, window=5))
    assert k == pytest.approx(nominal, rel=0.01)


@pytest.mark.parametrize("name", VARIANTS)
def test_outputs_shapes_and_finite_on_hostile_inputs(name):
    gen = torch.Generator().manual_seed(0)
    cases = {
        "black": (torch.zeros(2, 3, 32, 32), torch.zeros(2, 3, 32, 32)),
        "white": (torch.ones(2, 3, 32, 32), torch.ones(2, 3, 32, 32)),
        "black far": (torch.rand(2, 3, 32, 32, generator=gen), torch.zeros(2, 3, 32, 32)),
        "speckled": (torch.rand(2, 3, 32, 32, generator=gen).round(),
                     torch.rand(2, 3, 32, 32, generator=gen).round()),
    }
    for kl in ("nominal", "centre", "auto"):
        ex = extractor(name, kl=kl)
        for label, (near, far) in cases.items():
            out = ex(near, far, H_N, H_F)
            assert out.relation.shape == out.relation_log.shape == out.mask.shape == (2, 1, 32, 32)
            assert out.k_l.shape == (2,)
            for field in ("relation", "relation_log", "mask", "k_l", "k_theta", "gain"):
                assert torch.isfinite(getattr(out, field)).all(), (label, kl, field)


def test_reference_is_normalised_and_inverted():
    out = extractor("reference")(*flat_pair(0.3, 0.4), H_N, H_F)
    for t in (out.relation, out.relation_log):
        assert float(t.min()) == pytest.approx(0, abs=1e-6)
        assert float(t.max()) == pytest.approx(1, abs=1e-6)


def test_none_is_zero_but_keeps_kl_and_mask():
    near, far = flat_pair(0.3, 0.1)
    out = extractor("none")(near, far, H_N, H_F)
    assert float(out.relation.abs().max()) == 0 and float(out.relation_log.abs().max()) == 0
    assert out.mask.sum() > 0 and float(out.k_l) > 0


def test_mask_flags_near_and_gained_far():
    near, far = torch.full((1, 3, 8, 8), 0.5), torch.full((1, 3, 8, 8), 0.01)
    near[:, 0, 1, 1] = 0.96
    far[:, :, 5, 5] = 0.2  # gained by ~17: over-exposed in the gained far image
    out = extractor("paper", kl="nominal")(near, far, H_N, H_F)
    assert out.mask[0, 0, 1, 1] == 1 and out.mask[0, 0, 5, 5] == 1
    assert out.mask.sum() == 2


def test_mask_from_raw_reads_the_undenoised_captures():
    """``mask_from=raw``: M_R flags what the raw captures (or their RGB max) over-expose, not
    what a denoiser brightened."""
    raw_near, raw_far = torch.full((1, 3, 8, 8), 0.5), torch.full((1, 3, 8, 8), 0.01)
    raw_near[:, 1, 2, 3] = 1.0
    near, far = raw_near.clone(), raw_far.clone()
    near[:, :, 6, 6] = 0.97  # brightened by the denoiser
    near[:, :, 2, 3] = 0.9  # a clipped pixel the denoiser pulled down
    by_denoised = extractor("exact", kl="nominal")(near, far, H_N, H_F, raw=(raw_near, raw_far))
    assert by_denoised.mask[0, 0, 6, 6] == 1 and by_denoised.mask.sum() == 1
    ex = extractor("exact", kl="nominal", mask_from="raw")
    by_raw = ex(near, far, H_N, H_F, raw=(raw_near, raw_far))
    assert by_raw.mask[0, 0, 2, 3] == 1 and by_raw.mask.sum() == 1
    rgb_max = ex(near, far, H_N, H_F, raw=(raw_near.amax(1, True), raw_far.amax(1, True)))
    torch.testing.assert_close(rgb_max.mask, by_raw.mask, rtol=0, atol=0)
    torch.testing.assert_close(by_raw.relation, by_denoised.relation)  # only the mask moves
    assert ex(near, far, H_N, H_F).mask[0, 0, 6, 6] == 1  # no raw given: the pair is raw
    with pytest.raises(ConfigError, match="mask_from"):
        extractor("exact", mask_from="noisy")
    with pytest.raises(InputError, match=r"raw captures must be .*got \(1, 1, 8, 1\)"):
        ex(near, far, H_N, H_F, raw=(raw_near, raw_far[..., :1].amax(1, True)))


def test_bad_inputs_are_clear_errors():
    ex = extractor("exact")
    with pytest.raises(InputError, match="does not match"):
        ex(torch.zeros(1, 3, 8, 8), torch.zeros(1, 3, 8, 9), H_N, H_F)
    with pytest.raises(InputError, match="NaN"):
        ex(torch.full((1, 3, 8, 8), float("nan")), torch.zeros(1, 3, 8, 8), H_N, H_F)
    with pytest.raises(InputError, match=r"\(B, 3, H, W\)"):
        ex(torch.zeros(1, 1, 8, 8), torch.zeros(1, 1, 8, 8), H_N, H_F)
    with pytest.raises(ConfigError, match="kll"):
        registry.build("relation", {"name": "exact", "kll": "auto"})


def test_log_flatten_range():
    x = torch.linspace(0, 1, 11)
    y = log_flatten(x)
    assert float(y[0]) == 0 and float(y[-1]) == pytest.approx(1)
    assert (y[1:] > y[:-1]).all()


def test_reference_matches_release_formula():
    """An independent numpy transcription of the release's relation-map recipe."""
    near, far = flat_pair(0.3, 0.45, n=64)
    out = extractor("reference")(near, far, H_N, H_F)
    n_img, f_img = near[0].double().numpy(), far[0].double().numpy()
    k_l = n_img[:, 31, 31].mean() / max(f_img[:, 31, 31].mean(), 1e-5)
    y, x = np.ogrid[:64, :64]
    dist = np.sqrt((x - 31.5) ** 2 + (y - 31.5) ** 2) / 32
    a_n, a_f = np.arctan(dist / H_N), np.arctan(dist / H_F)
    coeff = (np.cos(a_f) - np.cos(a_n)) / np.cos(a_n)
    coeff = np.maximum(coeff / coeff.max(), 1e-5)
    time_map = np.cos(a_n) / np.cos(a_f)
    diff = np.abs(np.clip(time_map * k_l * f_img, 0, 1) - n_img).mean(0)
    rel = diff / coeff
    log_rel = np.log(np.maximum(rel, 1e-5))

    def inv(v):
        return 1 - (v - v.min()) / max(v.max() - v.min(), 1e-5)

    assert float(out.k_l) == pytest.approx(k_l, rel=1e-5)
    np.testing.assert_allclose(out.relation[0, 0].numpy(), inv(rel), atol=2e-3)
    np.testing.assert_allclose(out.relation_log[0, 0].numpy(), inv(log_rel), atol=2e-3)
    # Its mask looks at the far image gained by K_L alone.
    flagged = (n_img.max(0) > 0.95) | (np.clip(k_l * f_img, 0, 1).max(0) > 0.95)
    np.testing.assert_array_equal(out.mask[0, 0].numpy(), flagged.astype(np.float32))


@pytest.mark.parametrize("grid", ["convention", "reference"])
def test_crop_cosines_are_the_sample_cosines_at_the_window(grid):
    whole = flat_cosines(32, 32, H_N, H_F, grid)
    crop = torch.tensor([[3, 17, 32, 32], [0, 0, 32, 32]])
    parts = flat_cosines(8, 8, H_N, H_F, grid, crop=crop)
    for w, p in zip(whole, parts, strict=True):
        assert p.shape == (2, 1, 8, 8)
        torch.testing.assert_close(p[0], w[0, :, 3:11, 17:25])
        torch.testing.assert_close(p[1], w[0, :, :8, :8])


def test_crop_kl_is_measured_at_the_sample_centre_or_nominal():
    """A crop holding the sample's centre window measures K_L there (as the whole image
    does); one that does not gets the nominal value instead of an off-centre ratio."""
    near, far = flat_pair(0.3, 0.4, n=64)
    nominal = (H_F / H_N) ** 2
    whole = estimate_kl(near, far, "centre", 99.0, window=4)
    # 16-px crops: rows 24..39 hold the central window (rows 30..33); rows 0..15 do not.
    crop = torch.tensor([[24, 24, 64, 64], [0, 0, 64, 64]])
    pair = [torch.cat([t[..., 24:40, 24:40], t[..., :16, :16]]) for t in (near, far)]
    got = estimate_kl(*pair, "centre", 99.0, window=4, crop=crop)
    torch.testing.assert_close(got[0], whole[0])
    assert got[1] == 99.0
    assert abs(float(whole[0]) / nominal - 1) < 0.03  # off-axis falloff inside the window
    auto = estimate_kl(*pair, "auto", nominal, window=4, crop=crop)
    torch.testing.assert_close(auto, torch.tensor([float(whole[0]), nominal]))


class _DimCentre(torch.nn.Module):
    """A denoiser that, like the shipped one on photos, darkens the near image's centre."""

    def forward(self, near: torch.Tensor, far: torch.Tensor):
        near = near.clone()
        c = near.shape[-1] // 2
        near[..., c - 12 : c + 12, c - 12 : c + 12] *= 0.1
        return near, far


class _Zeros(torch.nn.Module):
    def forward(self, x):
        return x.near.new_zeros(x.near.shape[0], 10, *x.near.shape[-2:])


def _dim_centre_model(window: int):
    from nfp.learn.model import MaterialModel

    return MaterialModel(_DimCentre(), _Zeros(), extractor("exact", kl="auto", window=window),
                         {"near": H_N, "far": H_F, "exposure_ratio": 1.0}, {})


@pytest.mark.parametrize("window", [1, 16])
def test_kl_is_measured_on_the_undenoised_captures(window):
    from nfp.learn.inference import estimate

    near, far = flat_pair(0.3, 0.6)
    model, nominal = _dim_centre_model(window), (H_F / H_N) ** 2
    assert float(model(near, far).relation.k_l[0]) == pytest.approx(nominal, rel=0.01)
    est = estimate(model, near, far, H_N, H_F)
    assert float(est.relation.k_l[0]) == pytest.approx(nominal, rel=0.01)
    # ... and the far photo's exposure gain reaches it: a 2x brighter far shot, declared
    est = estimate(model, near, far * 0.5, H_N, H_F, exposure_ratio=2.0)
    assert float(est.relation.k_l[0]) == pytest.approx(nominal, rel=0.01)


def test_kl_window_averages_capture_noise_out():
    near, far = flat_pair(0.3, 0.6)
    nominal, gen = (H_F / H_N) ** 2, torch.Generator().manual_seed(0)
    errors = {1: [], 16: []}
    for _ in range(8):
        noisy_far = (far + 0.005 * torch.randn(far.shape, generator=gen)).clamp(0, 1)
        for window in errors:
            k_l = extractor("exact", kl="auto", window=window).measure_kl(near, noisy_far, H_N, H_F)
            errors[window].append(abs(float(k_l[0]) / nominal - 1))
    assert max(errors[16]) < 0.05 < max(errors[1])


def flat_capture(h: float, d: float = 0.5, r: float = 1.0) -> torch.Tensor:
    """Clipped linear capture ``(1, 3, N, N)`` of a flat uniform material lit from height h."""
    return torch.from_numpy(render_flat((d,) * 3, r, (0.04,) * 3, N, h)).float()[None].clamp(0, 1)


def test_cosines_take_one_near_height_per_image():
    heights = torch.tensor([1.5, H_N, 4.0])
    batched = flat_cosines(32, 32, heights, H_F, dtype=torch.float64)
    for i, h in enumerate(heights.tolist()):
        for got, want in zip(batched, flat_cosines(32, 32, h, H_F, dtype=torch.float64),
                             strict=True):
            torch.testing.assert_close(got.expand(3, -1, -1, -1)[i], want[0])


def test_kl_heights_follow_a_moved_near_shot():
    # A hand-held near shot 1 unit above h_N (CONVENTIONS section 5: z ~ N(0, 1)). K_L is
    # (h_F / z)^2 at the centre; the geometry of that height cancels the diffuse term of
    # the exact map again, the nominal geometry leaves a residual that follows the albedo.
    z = H_N + 1.0
    near, far = flat_capture(z), flat_capture(H_F)
    ring = torch.from_numpy(np.abs(radius() - 0.6) < 0.01)
    moved = extractor("exact", kl="centre", window=1, heights="kl")(near, far, H_N, H_F)
    nominal = extractor("exact", kl="centre", window=1)(near, far, H_N, H_F)
    assert moved.h_near.item() == pytest.approx(z, rel=2e-3)
    assert nominal.h_near.item() == pytest.approx(H_N)
    assert moved.relation[0, 0][ring].mean() < 0.05 * nominal.relation[0, 0][ring].mean()


def test_kl_heights_are_nominal_where_kl_is_or_implausible():
    ex = extractor("exact", heights="kl", height_range=[0.5, 2.0])
    nominal = torch.tensor([(H_F / H_N) ** 2])
    assert ex.near_height(nominal, H_N, H_F).item() == pytest.approx(H_N, rel=1e-6)
    # z = 0.6 h_N and 1.9 h_N are plausible; h_F and h_F / 100 are not: they get h_N.
    implied = torch.tensor([0.6 * H_N, 1.9 * H_N, H_F, H_F / 100])
    got = ex.near_height((H_F / implied) ** 2, H_N, H_F)
    torch.testing.assert_close(got, torch.tensor([0.6 * H_N, 1.9 * H_N, H_N, H_N]))
    # Nominal heights ignore K_L.
    same = extractor("exact").near_height(torch.tensor([1.0]), H_N, H_F)
    assert same.item() == pytest.approx(H_N)


def test_kl_height_options_are_checked():
    with pytest.raises(ConfigError, match=r"relation\.heights"):
        extractor("exact", heights="oracle")
    with pytest.raises(ConfigError, match="height_range"):
        extractor("exact", height_range=[1.2, 2.0])
    with pytest.raises(ConfigError, match="reaches h_F"):
        extractor("exact", heights="kl", height_range=[0.5, 5.0]).near_height(
            torch.tensor([16.0]), H_N, H_F)
