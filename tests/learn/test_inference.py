"""Tiled inference: coverage, seamless blending, full-resolution relation geometry; plan."""

from __future__ import annotations

import itertools
import math
import re

import pytest
import torch
from omegaconf import OmegaConf
from torch import nn

from nfp.app.loading import compose_config
from nfp.app.tasks.plan import plan
from nfp.errors import ConfigError, InputError
from nfp.learn.fill import DEFAULT_FILL
from nfp.learn.inference import (
    DEFAULT_SYMMETRIES,
    OVERLAP,
    TILE,
    blend_window,
    estimate,
    scaled,
    tile_starts,
    tiled,
    transform_image,
    untransform_maps,
)
from nfp.learn.model import MaterialModel, build_model
from nfp.learn.nets.interfaces import PredictorInputs
from nfp.physics.render import capture_pair
from nfp.physics.svbrdf import SVBRDF


@pytest.mark.parametrize("size, tile, overlap", [(256, 256, 32), (600, 256, 32), (1000, 128, 16)])
def test_tiles_cover_with_the_overlap(size, tile, overlap):
    starts = tile_starts(size, tile, overlap)
    assert starts[0] == 0 and starts[-1] + min(tile, size) == size
    assert all(b - a <= tile - overlap for a, b in itertools.pairwise(starts))


def test_blending_reproduces_a_smooth_image_exactly():
    y, x = torch.meshgrid(torch.linspace(0, 1, 300), torch.linspace(0, 1, 470), indexing="ij")
    image = torch.stack([torch.sin(7 * x) * torch.cos(5 * y), x * y])[None]
    out = tiled(lambda r, c: image[..., r, c], 300, 470, 128, 24)
    torch.testing.assert_close(out, image, atol=1e-6, rtol=1e-6)
    w = blend_window(64, 16)
    assert w[32, 32] == 1 and w[0, 0] < 1e-2 and torch.allclose(w, w.flip(0))


def test_overlap_must_fit_the_tile():
    with pytest.raises(ConfigError, match="overlap"):
        tiled(lambda r, c: torch.zeros(1, 1, 1, 1), 10, 10, 8, 4)


class PointwisePredictor(nn.Module):
    """A 1x1 map of the relation features: tiling must not change its output at all."""

    def __init__(self) -> None:
        super().__init__()
        self.mix = nn.Conv2d(9, 10, 1)

    def forward(self, inputs: PredictorInputs) -> torch.Tensor:
        rel = inputs.relation
        feats = torch.cat([inputs.near, inputs.far, rel.relation_log, rel.gain / 20,
                           rel.k_theta.expand_as(rel.gain)], 1)
        return torch.tanh(self.mix(feats))


def test_tiled_estimate_equals_whole_image_for_a_pointwise_network():
    cfg = compose_config(["denoiser=none"])
    base = build_model(cfg)
    torch.manual_seed(0)
    model = MaterialModel(base.denoiser, PointwisePredictor(), base.relation, base.capture,
                          base.config)
    m = SVBRDF.constant(d=0.4, r=0.4, s=0.05, size=200)
    near, far = capture_pair(m, 2.414, 10.0, 16.0)
    whole = estimate(model, near, far, 2.414, 10.0, tile=256, overlap=32)
    parts = estimate(model, near, far, 2.414, 10.0, tile=64, overlap=16)
    for a, b in zip(whole.svbrdf.maps().values(), parts.svbrdf.maps().values(), strict=True):
        torch.testing.assert_close(a, b, atol=2e-4, rtol=1e-4)


def test_a_brighter_far_exposure_is_brought_to_the_trained_one():
    """A far photo exposed 8x longer (exposure ratio 1/8) gives the network the same inputs,
    hence the same maps, as the far capture at the model's own exposure."""
    torch.manual_seed(0)
    model = build_model(compose_config(["denoiser=none"]))
    m = SVBRDF.constant(d=0.3, r=0.5, s=0.04, size=64)
    near, far = capture_pair(m, 2.414, 10.0, 16.0)
    assert far.max() * 8 < 1  # no clipping in the brighter photo
    plain = estimate(model, near, far, 2.414, 10.0)
    bright = estimate(model, near, far * 8, 2.414, 10.0, exposure_ratio=1 / 8)
    torch.testing.assert_close(bright.svbrdf.d, plain.svbrdf.d, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(bright.relation.k_l, plain.relation.k_l)
    ignored = estimate(model, near, far * 8, 2.414, 10.0)  # the ratio matters
    assert (ignored.svbrdf.d - plain.svbrdf.d).abs().max() > 1e-3


def test_a_far_photo_from_another_height_is_brought_to_the_trained_one():
    """A far shot from 12 (8), told as such, is brought within 2 (3) % of the far shot from
    the model's 10 (untold: 29 (51) % off), so the maps that follow its brightness, d and
    s, are about those of the shot from 10. (The normals and roughness of this untrained
    network follow the relation's shape, which the far-field geometry moves a little.) The
    network's maps: infer.fill=uniform would fit this constant, far height included."""
    torch.manual_seed(0)
    model = build_model(compose_config(["denoiser=none"]))
    m = SVBRDF.constant(d=0.3, r=0.5, s=0.04, size=64)
    near, far = capture_pair(m, 2.414, 10.0, 16.0)
    plain = estimate(model, near, far, 2.414, 10.0, symmetries=1, fill="clipped").svbrdf
    for h_far in (12.0, 8.0):
        other = capture_pair(m, 2.414, h_far, 16.0)[1]
        told_est = estimate(model, near, other, 2.414, h_far, symmetries=1, fill="clipped")
        assert told_est.far_gain == pytest.approx((h_far / 10.0) ** 2)
        told = told_est.svbrdf
        untold = estimate(model, near, other, 2.414, 10.0, symmetries=1, fill="clipped").svbrdf
        for k in ("d", "s"):
            off_told = (getattr(told, k) - getattr(plain, k)).abs().mean()
            off_untold = (getattr(untold, k) - getattr(plain, k)).abs().mean()
            assert off_told < 0.3 * off_untold, (h_far, k, off_told, off_untold)


def test_scaling_a_capture_down_leaves_its_clipped_values_clipped():
    x = torch.tensor([0.0, 0.4, 1.0, 1.5]).view(1, 1, 1, 4)
    for gain, want in ((0.5, [0.0, 0.2, 1.0, 0.75]),  # 1.5: a float capture's value
                       (2.0, [0.0, 0.8, 1.0, 1.0]), (1.0, [0.0, 0.4, 1.0, 1.0])):
        torch.testing.assert_close(scaled(x, gain).flatten(), torch.tensor(want))


def test_a_far_highlight_clipped_in_a_longer_exposure_stays_over_exposed():
    """A far photo exposed 8x longer than in training, with a clipped highlight: scaled to
    the trained exposure, the highlight is still in the over-exposure mask M_R."""
    torch.manual_seed(0)
    model = build_model(compose_config(["denoiser=none"]))
    near = torch.full((1, 3, 32, 32), 0.3)
    far = torch.full((1, 3, 32, 32), 0.2)
    far[..., 12:20, 12:20] = 1.0
    est = estimate(model, near, far, 2.414, 10.0, exposure_ratio=1 / 8, symmetries=1)
    assert est.relation.mask[0, 0, 12:20, 12:20].min() == 1
    assert est.relation.mask[0, 0, :8, :8].max() == 0


class Brighten(nn.Module):
    """A 'denoiser' that brightens both captures 1.6x (as the trained one can on matte
    samples)."""

    def __init__(self) -> None:
        super().__init__()
        self.unused = nn.Parameter(torch.zeros(()))  # estimate() reads the device from it

    def forward(self, near: torch.Tensor, far: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return (near * 1.6).clamp(0, 1), (far * 1.6).clamp(0, 1)


@pytest.mark.parametrize("mask_from", ["denoised", "raw"])
def test_inference_and_training_see_the_same_mask(mask_from):
    """estimate() (tiled, far exposure brought to the trained one) and the training forward
    form M_R alike; with ``mask_from=raw`` it is the raw captures' mask."""
    cfg = compose_config(["denoiser=none", f"relation.mask_from={mask_from}"])
    base = build_model(cfg)
    model = MaterialModel(Brighten(), PointwisePredictor(), base.relation, base.capture,
                          base.config)
    m = SVBRDF.constant(d=0.35, r=0.3, s=0.04, size=96)
    near, far = capture_pair(m, 2.414, 10.0, 16.0)
    train_mask = model(near.clamp(0, 1), far.clamp(0, 1)).relation.mask
    infer_mask = estimate(model, near, far * 4, 2.414, 10.0, exposure_ratio=1 / 4,
                          tile=64, overlap=16).relation.mask
    torch.testing.assert_close(infer_mask, train_mask, rtol=0, atol=0)
    raw_flagged = base.relation(near.clamp(0, 1), far.clamp(0, 1), 2.414, 10.0).mask.mean()
    if mask_from == "raw":
        assert train_mask.mean() == raw_flagged
    else:  # the brightened pair over-exposes more
        assert train_mask.mean() > raw_flagged


def test_tiled_network_output_has_no_seams():
    """The real (small) network on tiles: the tiled result stays close to the whole-image
    one, and is no rougher across tile borders than elsewhere."""
    torch.manual_seed(0)
    model = build_model(compose_config(["denoiser=none"]))
    m = SVBRDF.constant(d=0.5, r=0.5, s=0.04, size=192)
    near, far = capture_pair(m, 2.414, 10.0, 16.0)
    whole = estimate(model, near, far, 2.414, 10.0, tile=256).svbrdf.d
    tiles = estimate(model, near, far, 2.414, 10.0, tile=96, overlap=24).svbrdf.d
    assert (whole - tiles).abs().mean() < 0.05
    step = (tiles[..., :, 1:] - tiles[..., :, :-1]).abs().mean((0, 1, 2))
    border = [s + 95 for s in tile_starts(192, 96, 24)[:-1]]  # last column of each tile
    assert step[border].max() < 4 * step.median() + 1e-3


def test_plan_follows_the_papers_geometry():
    cam = OmegaConf.create({"fov": None, "focal_mm": 4.0, "sensor_mm": 4.0 * 2 / 2.414})
    p = plan(cam, 2.414, 10.0, 10.0)
    assert p["closest_framing_h"] == pytest.approx(2.414, rel=1e-6)
    assert p["near_cm"] == pytest.approx(12.07, rel=1e-3)
    assert p["far_cm"] == pytest.approx(50.0) and p["zoom_far"] == pytest.approx(10 / 2.414)
    assert p["feasible"] and p["settings"] == "capture.near=2.414 capture.far=10"
    narrow = plan(OmegaConf.create({"fov": 30.0, "aspect": 1.0}), 2.414, 10.0, 10.0)
    assert not narrow["feasible"]
    expected = 1 / (math.tan(math.radians(15)) / math.sqrt(2))
    assert narrow["closest_framing_h"] == pytest.approx(expected)
    with pytest.raises(ConfigError, match=r"camera\.fov"):
        plan(OmegaConf.create({}), 2.414, 10.0, 10.0)


# ---- the Python API refuses what would give wrong maps --------------------------------
@pytest.fixture(scope="module")
def small_model() -> MaterialModel:
    torch.manual_seed(0)
    return build_model(compose_config(["denoiser=none"]))


@pytest.fixture(scope="module")
def captures() -> tuple[torch.Tensor, torch.Tensor]:
    return capture_pair(SVBRDF.constant(d=0.4, r=0.4, s=0.05, size=32), 2.414, 10.0, 16.0)


def bad_inputs(near: torch.Tensor, far: torch.Tensor) -> dict[str, tuple[object, object, str]]:
    """Case -> (near, far, what the message must say)."""
    inf = near.clone()
    inf[0, 0, 3, 3] = math.inf
    return {
        "uint8": ((near * 255).to(torch.uint8), far, "torch.uint8 tensor"),
        "int": ((near * 255).long(), far, "torch.int64 tensor"),
        "bool": (near > 0.1, far, "torch.bool tensor"),
        "inf": (inf, far, "near has 1 NaN/inf values"),
        "nan": (near, far * math.nan, "far has 3072 NaN/inf values"),
        "numpy": (near.numpy(), far, "must be a torch.Tensor (B, 3, H, W), got ndarray"),
        "list": (near.tolist(), far, "got list"),
        "size": (near, far[..., :16, :16], "differ in shape"),
        "batch": (near.expand(2, -1, -1, -1), far, "differ in shape"),
        "empty": (near[:0], far[:0], "is empty"),
        "channels": (near[:, :1], far, "must be (B, 3, H, W)"),
    }


@pytest.mark.parametrize("case", ["uint8", "int", "bool", "inf", "nan", "numpy", "list", "size",
                                  "batch", "empty", "channels"])
def test_predict_and_estimate_refuse_bad_inputs_clearly(case, small_model, captures):
    near, far, needle = bad_inputs(*captures)[case]
    with pytest.raises(InputError, match=re.escape(needle)):
        small_model.predict(near, far)
    with pytest.raises(InputError, match=re.escape(needle)):
        estimate(small_model, near, far, 2.414, 10.0)


def test_float64_and_float16_captures_are_converted(small_model, captures):
    near, far = captures
    ref = small_model.predict(near, far).d
    for dtype in (torch.float64, torch.float16):
        got = small_model.predict(near.to(dtype), far.to(dtype)).d
        assert got.dtype == torch.float32
        torch.testing.assert_close(got, ref, atol=2e-2, rtol=0)
        assert estimate(small_model, near.to(dtype), far.to(dtype), 2.414, 10.0).svbrdf.d.dtype \
            == torch.float32


def test_predict_is_estimate_with_the_models_own_capture(small_model):
    """One forward path: ``predict`` gives ``estimate``'s maps at the model's distances and
    exposure, the same numbers as the training forward below the tile size, and tiles above
    it; it leaves the training mode as it was."""
    gen = torch.Generator().manual_seed(3)
    near, far = torch.rand(2, 3, 48, 40, generator=gen), torch.rand(2, 3, 48, 40, generator=gen)
    c = small_model.capture
    small_model.train()
    got = small_model.predict(near, far, symmetries=1)  # one run: the training forward's
    assert small_model.training
    want = estimate(small_model, near, far, c["near"], c["far"], c["exposure_ratio"],
                    symmetries=1).svbrdf
    assert not small_model.training
    with torch.no_grad():
        forward = SVBRDF.from_network(small_model(near, far).svbrdf)
    for a, b, f in zip(got.maps().values(), want.maps().values(), forward.maps().values(),
                       strict=True):
        assert torch.equal(a, b)
        torch.testing.assert_close(a, f, atol=1e-5, rtol=1e-5)
    big_near, big_far = torch.rand(1, 3, 320, 300, generator=gen), torch.rand(1, 3, 320, 300,
                                                                              generator=gen)
    # above the training resolution too: estimate's defaults (infer.detail, tiles)
    big = small_model.predict(big_near, big_far).d
    assert torch.equal(big, estimate(small_model, big_near, big_far, c["near"], c["far"],
                                     tile=TILE, overlap=OVERLAP, detail="guided").svbrdf.d)
    assert (big - estimate(small_model, big_near, big_far, c["near"], c["far"],
                           detail="tiles").svbrdf.d).abs().max() > 1e-4


@pytest.mark.parametrize("mirror, k", [(False, 1), (True, 0), (True, 3), (False, 2)])
def test_the_symmetry_ensemble_is_equivariant(mirror, k, small_model):
    """The 8-fold ensemble of a mirrored or turned pair is the ensemble's maps mirrored or
    turned (normals included): it averages over the whole group. A single run is not (the
    network is not equivariant), so the check has teeth."""
    gen = torch.Generator().manual_seed(5)
    m = SVBRDF.from_network(torch.rand(1, 10, 40, 40, generator=gen) * 2 - 1)
    near, far = capture_pair(m, 2.414, 10.0, 16.0)
    moved = [transform_image(t, mirror, k) for t in (near, far)]
    for sym, equal in ((8, True), (1, False)):
        est = estimate(small_model, near, far, 2.414, 10.0, symmetries=sym).svbrdf
        back = untransform_maps(estimate(small_model, *moved, 2.414, 10.0,
                                         symmetries=sym).svbrdf, mirror, k)
        diffs = [float((a - b).abs().max()) for a, b in zip(back.maps().values(),
                                                             est.maps().values(), strict=True)]
        assert (max(diffs) < 1e-4) == equal, diffs


def test_symmetry_ensembles_keep_the_shape_and_refuse_other_counts(small_model):
    gen = torch.Generator().manual_seed(6)  # not square: 8 turns by quarter turns and back
    near, far = torch.rand(1, 3, 32, 44, generator=gen), torch.rand(1, 3, 32, 44, generator=gen)
    plain = estimate(small_model, near, far, 2.414, 10.0, symmetries=1).svbrdf
    for sym in (2, 4, 8):
        got = small_model.predict(near, far, sym)
        assert got.n.shape == plain.n.shape
        torch.testing.assert_close(got.n.norm(dim=1), torch.ones_like(got.n[:, 0]))
        assert 0 < float((got.d - plain.d).abs().mean()) < 0.1  # an average near the run
    with pytest.raises(ConfigError, match=r"infer\.symmetries must be one of"):
        estimate(small_model, near, far, 2.414, 10.0, symmetries=3)


def test_every_entry_point_runs_the_default_ensemble(small_model):
    """``infer.symmetries`` (tasks), ``estimate`` and ``predict`` (the API) default alike."""
    assert int(compose_config([]).infer.symmetries) == DEFAULT_SYMMETRIES == 2
    gen = torch.Generator().manual_seed(7)
    near, far = torch.rand(1, 3, 24, 24, generator=gen), torch.rand(1, 3, 24, 24, generator=gen)
    ensemble = estimate(small_model, near, far, 2.414, 10.0, symmetries=2).svbrdf.d
    assert torch.equal(estimate(small_model, near, far, 2.414, 10.0).svbrdf.d, ensemble)
    assert torch.equal(small_model.predict(near, far).d, ensemble)


@pytest.mark.parametrize("h_near, h_far", [(0.0, 10.0), (-1.0, 10.0), (10.0, 10.0), (12.0, 4.0)])
def test_estimate_refuses_impossible_distances(h_near, h_far, small_model, captures):
    with pytest.raises(ConfigError, match=r"0 < h_near < h_far"):
        estimate(small_model, *captures, h_near, h_far)


def test_the_default_leaves_clean_captures_clean():
    """Issue 12: the default leaves clean captures clean. On ideal captures of unseen
    validation materials, each capture the predictor is given is within 10 % of the input
    (mean absolute difference over the mean). Since session 21 the default runs no
    denoiser: its joint-trained one changed such captures by up to 18 %, and the predictor
    alone validated better (MODEL_CARD.md, "Session 21"); a later default with a denoiser
    must keep this."""
    from nfp.app.loading import load_model
    from nfp.evaluation.clean_inputs import DENOISER_CHANGE, denoiser_change
    from nfp.learn.data import dataset

    model = load_model("default")
    ds = dataset(compose_config(["task=eval"]), "val", 128, 4)
    for i in range(len(ds)):
        assert max(denoiser_change(model, ds[i]["near"][None], ds[i]["far"][None])) \
            < DENOISER_CHANGE


def constancy_failures(fill: str) -> list:
    """The constant materials the shipped default does not return constant with ``fill``."""
    from nfp.app.loading import load_model
    from nfp.evaluation.clean_inputs import CONSTANTS, constancy

    model = load_model("default")
    return [(got.material, got.inside, got.outside)
            for got in (constancy(model, d, r, s, fill=fill) for d, r, s in CONSTANTS)
            if not got.passed]


def test_a_constant_material_under_a_saturated_highlight_comes_back_constant():
    """Issue 12's constancy criterion, on the default's own inference (infer.fill=uniform):
    the photos of each constant material are explained by a constant, whose maps it gets."""
    assert DEFAULT_FILL == "uniform"
    failed = constancy_failures(DEFAULT_FILL)
    assert not failed, failed


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="issue 12: the network itself (infer.fill=clipped) "
                   "still puts a disc or a ring under a saturated highlight on four of the "
                   "nine constant materials (RMSE to the map's mean inside the disc: d=0.5 "
                   "r=0.15 s=0.04 diffuse 0.043, d=0.2 r=0.5 s=0.3 specular 0.032, "
                   "d=(0.1, 0.3, 0.5) r=0.15 roughness 0.029, d=(0.5, 0.2, 0.1) r=0.2 "
                   "diffuse 0.020); textured samples keep such structure under a highlight")
def test_the_network_alone_returns_a_constant_material_constant():
    failed = constancy_failures("clipped")
    assert not failed, failed
