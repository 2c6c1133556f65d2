"""The fill of maps where both captures clipped, and the diffuse colour where the near one
clipped (nfp.learn.fill)."""

from __future__ import annotations

import logging

import pytest
import torch

from nfp.app.loading import compose_config
from nfp.errors import ConfigError
from nfp.learn.fill import (
    DEFAULT_FILL,
    GROW,
    MAX_FRACTION,
    clipped_regions,
    fill_clipped,
    pull_push,
)
from nfp.learn.inference import estimate
from nfp.learn.model import build_model
from nfp.physics.render import capture_pair
from nfp.physics.svbrdf import SVBRDF


def disc(size: int, radius: float, centre: tuple[float, float] | None = None) -> torch.Tensor:
    """``(1, 1, size, size)`` bool: a disc of ``radius`` px."""
    cy, cx = centre or ((size - 1) / 2, (size - 1) / 2)
    y, x = torch.meshgrid(torch.arange(size), torch.arange(size), indexing="ij")
    return ((y - cy) ** 2 + (x - cx) ** 2 <= radius**2)[None, None]


def test_pull_push_keeps_known_pixels_and_fills_a_ramp_smoothly():
    y, x = torch.meshgrid(torch.linspace(0, 1, 64), torch.linspace(0, 1, 64), indexing="ij")
    ramp = (0.2 + 0.5 * x + 0.2 * y)[None, None].repeat(1, 2, 1, 1)
    hole = disc(64, 10)
    known = (~hole).float()
    broken = torch.where(hole, torch.tensor(5.0), ramp)
    got = pull_push(broken, known)
    assert torch.equal(got[~hole.expand_as(got)], ramp[~hole.expand_as(ramp)])
    # a smooth interpolation of a linear field stays near it (no value from inside the hole)
    assert float((got - ramp).abs().max()) < 0.03
    constant = torch.full((1, 3, 32, 32), 0.7)
    assert torch.allclose(pull_push(constant.masked_fill(disc(32, 6), 0.0), (~disc(32, 6)).float()),
                          constant, atol=1e-6)


def test_pull_push_leaves_an_image_with_nothing_known_alone():
    x = torch.rand(2, 3, 16, 16)
    known = torch.ones(2, 1, 16, 16)
    known[1] = 0
    known[0, :, 4:8, 4:8] = 0
    got = pull_push(x, known)
    assert torch.equal(got[1], x[1])
    assert not torch.equal(got[0], x[0])


def test_the_region_is_where_both_clip_without_isolated_pixels_and_grown():
    near, far = torch.full((1, 3, 48, 48), 0.5), torch.full((1, 3, 48, 48), 0.5)
    core = disc(48, 6)
    near[core.expand_as(near)] = 1.0
    near[:, 0, 40, 5] = 1.0  # a single clipped noise pixel in both
    far[:, 0, 40, 5] = 1.0
    assert not clipped_regions(near, far, 0.95).highlight.any()  # the near shot alone clips
    far[core.expand_as(far)] = 1.0
    region = clipped_regions(near, far, 0.95).highlight
    assert not region[0, 0, 40, 5]
    assert torch.equal(region, disc(48, 6 + 1.5 * GROW) & region)  # within the grown disc
    assert region.sum() > core.sum()  # and larger than the clipped one: a highlight is filled


def test_the_region_is_the_whole_near_highlight_around_a_core_both_clip():
    size = 96
    near, far = torch.full((1, 3, size, size), 0.5), torch.full((1, 3, size, size), 0.5)
    held, alone = disc(size, 12, (30, 30)), disc(size, 12, (66, 66))
    near[(held | alone).expand_as(near)] = 1.0
    far[disc(size, 3, (30, 30)).expand_as(far)] = 1.0  # the far shot clips one core
    region = clipped_regions(near, far, 0.95).highlight
    assert torch.equal(region & held, held)  # all of that highlight, not only its core
    assert not (region & alone).any()  # the other one clips in the near shot alone
    assert torch.equal(region, disc(size, 12 + 1.5 * GROW, (30, 30)) & region)
    # the whole highlight's diffuse map comes from around it; its normals (a relief, A,
    # and another guess, B, in the core) and roughness only in the core, from around it
    m = SVBRDF.constant(d=0.3, r=0.4, s=0.04, size=size)
    a, b = (torch.nn.functional.normalize(torch.tensor(v), dim=0).view(1, 3, 1, 1)
            for v in ([0.3, 0.0, 1.0], [-0.3, 0.2, 1.0]))
    core, ring = disc(size, 3, (30, 30)), held & ~disc(size, 5, (30, 30))
    normals = torch.where(core, b, torch.where(held, a, m.n))
    rough = torch.where(core, 0.9, torch.where(held, 0.6, m.r))  # likewise
    guess = SVBRDF(normals, torch.where(held, 0.7, m.d), rough, m.s)
    got, regions = fill_clipped(guess, near, far, 0.95)
    assert torch.equal(regions.highlight, region)
    assert torch.allclose(got.d, m.d, atol=1e-5)
    assert float((got.n[..., 30, 30] - a[..., 0, 0]).abs().max()) < 0.03
    assert abs(float(got.r[..., 30, 30]) - 0.6) < 0.03
    assert torch.equal(got.r[ring], guess.r[ring])
    assert torch.allclose(got.n[ring.expand_as(got.n)], guess.n[ring.expand_as(got.n)], atol=1e-6)


def test_a_guess_under_a_highlight_clipped_in_both_is_replaced_by_its_surroundings():
    size = 64
    m = SVBRDF.constant(d=0.3, r=0.4, s=(0.6, 0.6, 0.6), size=size)
    hole = disc(size, 9)
    guess = SVBRDF(m.n, m.d, m.r, torch.where(hole, torch.tensor([0.9, 0.5, 0.2]).view(1, 3, 1, 1),
                                                  m.s))
    near = torch.where(hole, 1.0, 0.5).expand(1, 3, size, size)
    got, regions = fill_clipped(guess, near, near.clone(), 0.95)
    assert torch.equal(regions.highlight, clipped_regions(near, near, 0.95).highlight)
    assert regions.highlight.any()
    assert float((got.s - m.s).abs().max()) < 1e-5
    for want, have in ((m.d, got.d), (m.r, got.r), (m.n, got.n)):
        assert torch.allclose(have, want, atol=1e-6)
    # only near the region: a far corner is the input's exactly
    assert torch.equal(got.s[..., :4, :4], guess.s[..., :4, :4])


def test_an_over_exposed_capture_is_not_filled(caplog):
    size = 32
    m = SVBRDF.constant(d=0.3, r=0.4, s=0.5, size=size)
    m = SVBRDF(m.n, torch.rand(1, 3, size, size), m.r, m.s)
    near = torch.ones(1, 3, size, size)
    near[..., :10, :] = 0.5  # about 70 % clipped
    assert 1 - 10 / size > MAX_FRACTION
    with caplog.at_level(logging.WARNING, logger="nfp.learn.fill"):
        got, regions = fill_clipped(m, near, near.clone(), 0.95)
    assert torch.equal(got.d, m.d)
    assert "clipped in both captures: not filled" in caplog.text
    assert "its diffuse colour not taken from around it" in caplog.text
    assert not regions.highlight.any() and not regions.core.any() and not regions.near.any()


def test_a_tint_where_only_the_near_capture_clips_is_taken_out():
    size = 64
    m = SVBRDF.constant(d=0.3, r=0.4, s=0.04, size=size)
    hole = disc(size, 9)
    tinted = torch.where(hole, torch.tensor([0.33, 0.29, 0.25]).view(1, 3, 1, 1), m.d)
    guess = SVBRDF(m.n, tinted, m.r, m.s)
    near = torch.where(hole, 1.0, 0.5).expand(1, 3, size, size)
    far = torch.full((1, 3, size, size), 0.06)  # grey and far from clipping
    got, regions = fill_clipped(guess, near, far, 0.95)
    region, tint = regions.highlight, regions.near
    assert not region.any()  # the far photo does not clip: no map is filled
    assert torch.equal(tint, disc(size, 9 + 1.5 * GROW) & tint)  # grown, not further
    assert torch.equal(tint & hole, hole) and tint.sum() > hole.sum()
    # grey again, at the network's level (the mean of its channels: 0.29)
    assert torch.allclose(got.d, torch.where(hole, 0.29, m.d), atol=1e-5)
    for want, have in ((m.n, got.n), (m.r, got.r), (m.s, got.s)):
        assert torch.equal(have, want)


def test_a_colour_lost_under_a_near_only_clip_comes_back_from_around_it():
    size = 64
    colour = torch.tensor([0.5, 0.2, 0.1]).view(1, 3, 1, 1)
    m = SVBRDF.constant(d=(0.5, 0.2, 0.1), r=0.4, s=0.04, size=size)
    hole = disc(size, 9)
    lost = torch.where(hole, 0.9 * m.d.mean(1, keepdim=True), m.d)  # grey, a little darker
    near = torch.where(hole, 1.0, 0.5).expand(1, 3, size, size)
    got, _ = fill_clipped(SVBRDF(m.n, lost, m.r, m.s), near, 0.2 * m.d, 0.95)
    # the colour of the surroundings at the network's level
    assert torch.allclose(got.d, torch.where(hole, 0.9 * colour, m.d), atol=1e-5)


@pytest.fixture(scope="module")
def small_model():
    torch.manual_seed(0)
    return build_model(compose_config(["denoiser=none"]))


def test_estimate_fills_only_where_the_captures_clip(small_model):
    assert str(compose_config([]).infer.fill) == DEFAULT_FILL == "uniform"
    near, far = capture_pair(SVBRDF.constant(d=0.4, r=0.4, s=0.05, size=64), 2.414, 10.0, 16.0)
    assert float(near.max()) < 0.9  # nothing clips: nothing changes
    plain = estimate(small_model, near, far, 2.414, 10.0, fill="none").svbrdf
    assert torch.equal(estimate(small_model, near, far, 2.414, 10.0, fill="clipped").svbrdf.d,
                       plain.d)
    hole = disc(64, 5)
    near_c, far_c = near.masked_fill(hole, 1.0), far.masked_fill(hole, 1.0)
    # a constant sample: infer.fill=uniform would give it the constant (tests/learn/test_uniform.py)
    filled = estimate(small_model, near_c, far_c, 2.414, 10.0, fill="clipped")
    got = filled.svbrdf
    unfilled = estimate(small_model, near_c, far_c, 2.414, 10.0, fill="none")
    assert unfilled.filled is None
    regions = clipped_regions(near_c, far_c, small_model.relation.threshold)
    region, tint = regions.highlight, regions.near
    # what task=infer reports
    assert torch.equal(filled.filled, region) and torch.equal(filled.recoloured, tint)
    unfilled = unfilled.svbrdf
    for have, want, where in ((got.s, unfilled.s, region), (got.d, unfilled.d, tint)):
        outside = ~where.expand_as(have)
        assert torch.equal(have[outside], want[outside])
        assert not torch.equal(have, want)
    assert torch.equal(small_model.predict(near_c, far_c, fill="clipped").d, got.d)
    with pytest.raises(ConfigError, match=r"infer\.fill must be one of"):
        estimate(small_model, near, far, 2.414, 10.0, fill="inpaint")
