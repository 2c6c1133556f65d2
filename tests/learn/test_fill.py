"""The fill of maps where both captures clipped (nfp.learn.fill)."""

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
    both_clipped,
    fill_clipped,
    fill_region,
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
    assert not both_clipped(near, far, 0.95).any()  # the near shot alone clips the disc
    far[core.expand_as(far)] = 1.0
    region = both_clipped(near, far, 0.95)
    assert not region[0, 0, 40, 5]
    assert torch.equal(region, disc(48, 6 + 1.5 * GROW) & region)  # within the grown disc
    assert region.sum() > core.sum()  # and larger than the clipped one
    assert torch.equal(fill_region(near, far, 0.95), region)  # a highlight's size: filled


def test_a_guess_under_a_highlight_clipped_in_both_is_replaced_by_its_surroundings():
    size = 64
    m = SVBRDF.constant(d=0.3, r=0.4, s=(0.6, 0.6, 0.6), size=size)
    hole = disc(size, 9)
    guess = SVBRDF(m.n, m.d, m.r, torch.where(hole, torch.tensor([0.9, 0.5, 0.2]).view(1, 3, 1, 1),
                                                  m.s))
    near = torch.where(hole, 1.0, 0.5).expand(1, 3, size, size)
    got, region = fill_clipped(guess, near, near.clone(), 0.95)
    assert torch.equal(region, fill_region(near, near, 0.95))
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
        got, region = fill_clipped(m, near, near.clone(), 0.95)
    assert torch.equal(got.d, m.d)
    assert "clipped in both captures: not filled" in caplog.text
    assert not region.any() and not fill_region(near, near, 0.95).any()


@pytest.fixture(scope="module")
def small_model():
    torch.manual_seed(0)
    return build_model(compose_config(["denoiser=none"]))


def test_estimate_fills_only_where_both_captures_clip(small_model):
    assert str(compose_config([]).infer.fill) == DEFAULT_FILL == "clipped"
    near, far = capture_pair(SVBRDF.constant(d=0.4, r=0.4, s=0.05, size=32), 2.414, 10.0, 16.0)
    plain = estimate(small_model, near, far, 2.414, 10.0, fill="none").svbrdf
    assert torch.equal(estimate(small_model, near, far, 2.414, 10.0).svbrdf.d, plain.d)
    hole = disc(32, 5)
    near_c, far_c = near.masked_fill(hole, 1.0), far.masked_fill(hole, 1.0)
    filled = estimate(small_model, near_c, far_c, 2.414, 10.0)
    got = filled.svbrdf
    unfilled = estimate(small_model, near_c, far_c, 2.414, 10.0, fill="none")
    assert unfilled.filled is None
    region = both_clipped(near_c, far_c, small_model.relation.threshold)
    assert torch.equal(filled.filled, region)  # what task=infer reports
    unfilled = unfilled.svbrdf
    assert torch.equal(got.d[~region.expand_as(got.d)], unfilled.d[~region.expand_as(got.d)])
    assert not torch.equal(got.d, unfilled.d)
    assert torch.equal(small_model.predict(near_c, far_c).d, got.d)
    with pytest.raises(ConfigError, match=r"infer\.fill must be one of"):
        estimate(small_model, near, far, 2.414, 10.0, fill="inpaint")
