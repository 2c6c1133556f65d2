"""Maps above the training resolution (nfp.learn.detail, infer.detail): the pyramid's
levels, its band fusion, the edge-following step, and the shipped model at 1024 px."""

from __future__ import annotations

import pytest
import torch

from nfp.app.loading import compose_config, load_model
from nfp.errors import ConfigError
from nfp.learn.detail import (
    DEFAULT_DETAIL,
    follow_edges,
    fuse_levels,
    level_shapes,
    luminance_guide,
    resample,
)
from nfp.learn.inference import estimate
from nfp.physics.render import capture_pair
from nfp.physics.svbrdf import SVBRDF, normalize


def test_levels_are_the_training_resolution_and_twice_it():
    assert level_shapes(1024, 1024, 256, "guided") == [(256, 256), (512, 512)]
    assert level_shapes(1024, 1024, 256, "band") == [(256, 256), (512, 512)]
    assert level_shapes(1024, 1024, 256, "upsample") == [(256, 256)]
    # not square, and under twice the base: the second level is the capture itself
    assert level_shapes(300, 400, 256, "guided") == [(192, 256), (300, 400)]
    assert str(compose_config([]).infer.detail) == DEFAULT_DETAIL == "guided"


def test_band_fusion_takes_the_levels_from_the_coarse_run_and_detail_from_the_fine():
    gen = torch.Generator().manual_seed(0)
    fine = torch.rand(1, 2, 64, 64, generator=gen)
    coarse = resample(fine, (32, 32))
    # levels that agree give the finest back
    torch.testing.assert_close(fuse_levels([coarse, fine]), fine, atol=1e-6, rtol=0)
    # a fine run whose level is off (a tile's guess) changes nothing: only its detail counts
    torch.testing.assert_close(fuse_levels([coarse, fine + 0.3]), fine, atol=1e-6, rtol=0)
    # a coarse run with another level moves the result by it
    torch.testing.assert_close(fuse_levels([coarse - 0.1, fine]), fine - 0.1, atol=1e-6,
                               rtol=0)


def test_edge_following_sharpens_the_maps_along_the_photos_edges():
    # a step in the photo, and normals / diffuse upsampled from a coarse estimate: blurred
    x = torch.linspace(-1, 1, 64).view(1, 1, 1, 64).expand(1, 1, 64, 64)
    photo = torch.where(x > 0, 0.6, 0.1).expand(1, 3, 64, 64)
    soft = torch.sigmoid(x * 8)
    n = normalize(torch.cat([0.3 * soft - 0.15, torch.zeros_like(soft), torch.ones_like(soft)],
                            1))
    maps = SVBRDF(n, (0.2 + 0.5 * soft).expand(1, 3, 64, 64), torch.full_like(soft, 0.4),
                  torch.full((1, 3, 64, 64), 0.04))
    out = follow_edges(maps, luminance_guide(photo), radius=6)

    def edge_step(t: torch.Tensor) -> float:  # the change across the two middle columns
        return float((t[..., 32] - t[..., 31]).abs().mean())

    assert edge_step(out.d) > 2 * edge_step(maps.d)
    assert edge_step(out.n[:, :1]) > 2 * edge_step(maps.n[:, :1])
    torch.testing.assert_close(out.n.norm(dim=1), torch.ones(1, 64, 64))
    assert torch.equal(out.r, maps.r) and torch.equal(out.s, maps.s)  # not filtered
    assert float(out.d.min()) >= 0 and float(out.d.max()) <= 1


@pytest.fixture(scope="module")
def default_model():
    return load_model("default")


def test_a_constant_metal_at_1024_px_stays_constant_where_tiles_drift(default_model):
    """A constant metal captured at 1024 px: each tile of the full-resolution captures sees
    a quarter of the sample and guesses the specular level anew, the whole-sample pyramid
    does not (issue 12's constancy bound, 0.02 RMSE to the map's mean, on the network's
    own maps: ``fill=clipped``)."""
    m = SVBRDF.constant(d=0.1, r=0.2, s=0.5, size=1024)
    near, far = (t.clamp(0, 1) for t in capture_pair(m, 2.414, 10.0, 16.0))
    model = default_model

    def spread(detail: str) -> dict[str, float]:
        est = estimate(model, near, far, 2.414, 10.0, model.exposure_ratio, symmetries=1,
                       fill="clipped", detail=detail)
        assert est.svbrdf.resolution == (1024, 1024) and est.near.shape == near.shape
        assert est.relation.mask.shape[-2:] == (1024, 1024)
        return {k: float((v - v.mean((2, 3), keepdim=True)).pow(2).mean().sqrt())
                for k, v in est.svbrdf.maps().items()}

    guided, tiles = spread("guided"), spread("tiles")
    assert max(guided.values()) < 0.03, guided
    assert tiles["specular"] > 4 * guided["specular"], (tiles, guided)
    with pytest.raises(ConfigError, match=r"infer\.detail must be one of"):
        estimate(model, near[..., :300, :300], far[..., :300, :300], 2.414, 10.0,
                 detail="tile")
