"""Hand-held noise model (CONVENTIONS section 5)."""

from __future__ import annotations

import math

import pytest
import torch

from nfp import registry
from nfp.physics.noise import lognormal
from nfp.physics.render import capture
from nfp.physics.svbrdf import SVBRDF
from nfp.plugins import discover

discover()
H_N, H_F, E = 2.414, 10.0, 16.0


def noise(**params):
    return registry.build("noise", {"name": "handheld", **params})


def material(batch: int = 2) -> SVBRDF:
    return SVBRDF.cat([SVBRDF.constant(0.4, 0.3, 0.04, 16)] * batch)


def test_seeded_and_reproducible():
    m = material()
    a = noise()(m, H_N, H_F, E, torch.Generator().manual_seed(5))
    b = noise()(m, H_N, H_F, E, torch.Generator().manual_seed(5))
    c = noise()(m, H_N, H_F, E, torch.Generator().manual_seed(6))
    torch.testing.assert_close(a.near, b.near)
    torch.testing.assert_close(a.far_position, b.far_position)
    assert not torch.equal(a.near, c.near)
    assert a.near.min() >= 0 and a.near.max() <= 1 and a.far.max() <= 1


def test_position_offsets_have_the_paper_spread():
    gen = torch.Generator().manual_seed(0)
    pos = noise().positions(H_F, 40_000, gen)
    assert pos[:, 0].std() == pytest.approx(0.2, rel=0.03)
    assert pos[:, 1].std() == pytest.approx(0.2, rel=0.03)
    assert pos[:, 2].std() == pytest.approx(1.0, rel=0.03)
    assert pos[:, 2].mean() == pytest.approx(H_F, abs=0.02)
    near = noise().positions(H_N, 40_000, gen)
    assert near[:, 2].min() >= 0.5 * H_N  # floored: never on or under the sample


def test_lognormal_matches_its_linear_moments():
    x = lognormal(0.01, 0.005, 400_000, torch.Generator().manual_seed(1)).double()
    assert x.mean() == pytest.approx(0.01, rel=0.01)
    assert x.std() == pytest.approx(0.005, rel=0.02)


def test_sigma_levels_follow_the_configured_distribution():
    gen = torch.Generator().manual_seed(2)
    model = noise()
    s2 = math.log1p((0.03 / 0.005) ** 2)
    median = math.exp(math.log(0.005) - s2 / 2)
    far = model.sigmas("far", 100_000, gen)
    assert far.median() == pytest.approx(median, rel=0.03)
    assert far.max() <= 0.1  # capped
    near = model.sigmas("near", 100_000, gen)
    assert near.median() < far.median()


def test_zero_scales_give_the_ideal_capture():
    m = material()
    cap = noise(position_scale=0.0, snr_scale=0.0)(m, H_N, H_F, E, torch.Generator())
    torch.testing.assert_close(cap.near, capture(m, H_N, E).clamp(0, 1))
    torch.testing.assert_close(cap.far, capture(m, H_F, E).clamp(0, 1))
    ideal = registry.build("noise", {"name": "none"})(m, H_N, H_F, E, torch.Generator())
    torch.testing.assert_close(ideal.near, cap.near)
    assert ideal.far_position[:, 2].tolist() == [H_F, H_F]


def test_noise_changes_the_images_at_full_scale():
    m = material(4)
    ideal_far = capture(m, H_F, E).clamp(0, 1)
    cap = noise()(m, H_N, H_F, E, torch.Generator().manual_seed(3))
    assert (cap.far - ideal_far).abs().mean() > 1e-4
    assert cap.near_sigma.shape == (4,) and cap.near_position.shape == (4, 3)
