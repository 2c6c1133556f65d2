"""Registration plugins on synthetic photo pairs with a known far -> near homography.

The pairs (nfp.testing.synthetic.synthetic_pair) put a texture on a table, view it from a
random hand-held far position (scale change, rotation, perspective), and add an exposure
change, the flash falloff, sensor noise and a JPEG round trip.
"""

from __future__ import annotations

import inspect
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import yaml
from omegaconf import OmegaConf

import nfp.plugins
from nfp import registry
from nfp.app.loading import compose_config
from nfp.capture import registration as R
from nfp.errors import ConfigError, InputError, NfpError
from nfp.io import load_deschaintre_panels
from nfp.io.maps import load_deschaintre
from nfp.physics.svbrdf import SVBRDF
from nfp.testing import synthetic as synth
from nfp.testing.simulate import handheld_photos
from tests.benchmark_scripts import load_script

CONF = Path(__file__).resolve().parents[2] / "conf" / "registration"
SHAPE = (512, 512)


@pytest.fixture(scope="module", autouse=True)
def _plugins() -> None:
    nfp.plugins.discover()


def build(name: str, **params: object) -> R.Registrar:
    return registry.build("registration", {"name": name, **params})


def configured(*overrides: str) -> dict:
    """The ``registration`` node of the composed run config."""
    return OmegaConf.to_container(compose_config(list(overrides)).registration, resolve=True)


@pytest.fixture(scope="module")
def auto() -> R.Registrar:
    """``registration=auto`` as its config builds it (sift, markers, corner_box)."""
    return registry.build("registration", configured("registration=auto"))


def procedural_texture(index: int) -> np.ndarray:
    """A procedural material's albedo shaded by its normals, ``(256, 256, 3)``."""
    svbrdf = registry.build("material", {"name": "procedural", "seed": 3})(index, 256)
    light = torch.tensor([0.4, -0.3, 1.0])
    shade = (svbrdf.n[0] * (light / light.norm())[:, None, None]).sum(0).clamp(0, 1)
    return (svbrdf.d[0] * shade).permute(1, 2, 0).numpy()


@pytest.fixture(scope="module")
def bricks() -> np.ndarray:
    return procedural_texture(1)


@pytest.fixture(scope="module")
def wood() -> np.ndarray:
    return procedural_texture(4)


def make_pair(texture: np.ndarray, seed: int, shape: tuple[int, int] = SHAPE,
              scene: str = "table", **view: object) -> synth.SyntheticPair:
    rng = np.random.default_rng(seed)
    H, far_shape = synth.random_view(rng, shape, **view)
    pad = max(synth.preimage_pad(H, far_shape, shape), 64)
    sample = synth.fit_texture(texture, shape)
    if scene == "markers":
        world = synth.marker_scene(sample, pad, rng)
    elif scene.startswith("frame"):  # frame-dark-INSET / frame-light-INSET
        _, colour, inset = scene.split("-")
        levels = (0.02, 0.6) if colour == "dark" else (0.95, 0.05)
        world = synth.framed_scene(sample, pad, rng, frame_px=48, inset_px=int(inset),
                               frame_level=levels[0], ground_level=levels[1])
    else:
        world = synth.table_scene(sample, pad, rng)
    return synth.synthetic_pair(world, pad, shape, H, far_shape, rng)


# ---- shared machinery --------------------------------------------------------------
def test_to_gray8_encodes_gamma_luminance():
    img = np.full((4, 5, 3), 0.5, np.float32)
    g = R.to_gray8(img)
    assert g.shape == (4, 5) and g.dtype == np.uint8
    assert int(g[0, 0]) == round(255 * 0.5 ** (1 / 2.2))
    green = np.zeros((2, 2, 3), np.float32)
    green[..., 1] = 1.0
    assert int(R.to_gray8(green)[0, 0]) == round(255 * 0.7152 ** (1 / 2.2))
    with pytest.raises(InputError, match=r"\(H, W, 3\)"):
        R.to_gray8(np.zeros((8, 8), np.float32))


def test_scale_matrix_follows_cv2_resize():
    """A blob's centre moves exactly as scale_matrix says under downscale()."""
    h, w, (x0, y0) = 600, 800, (301.3, 207.8)
    ys, xs = np.mgrid[0:h, 0:w]
    blob = np.exp(-((xs - x0) ** 2 + (ys - y0) ** 2) / (2 * 12.0**2)).astype(np.float32)
    small, S = R.downscale(blob, 250)
    assert max(small.shape) == 250
    ys, xs = np.mgrid[0:small.shape[0], 0:small.shape[1]]
    centre = np.array([(xs * small).sum(), (ys * small).sum()]) / small.sum()
    np.testing.assert_allclose(centre, R.apply_homography(S, [x0, y0])[0], atol=0.02)
    assert np.array_equal(R.downscale(blob, 1000)[1], np.eye(3))


def test_fit_matches_composes_the_scaling_matrices():
    """Exact matches found at detection sizes give the full-resolution H exactly."""
    rng = np.random.default_rng(0)
    near_shape = (768, 1024)
    H, far_shape = synth.random_view(rng, near_shape)
    sn = R.scale_matrix(near_shape, (192, 256))
    sf = R.scale_matrix(far_shape, (far_shape[0] // 3, far_shape[1] // 3))
    far_pts = rng.uniform(0, 1, (50, 2)) * [far_shape[1], far_shape[0]]
    near_pts = R.apply_homography(H, far_pts)
    reg = R.fit_matches("x", R.apply_homography(sf, far_pts), R.apply_homography(sn, near_pts),
                        far_scale=sf, near_scale=sn, near_shape=near_shape, far_shape=far_shape,
                        threshold_px=1.0, min_inliers=12)
    assert R.corner_error(reg.H, H, near_shape) < 1e-4 and reg.rmse_px < 1e-4


def test_corner_spread_tells_spread_matches_from_clustered_ones():
    """Noisy matches over the whole sample pin the corners to a fraction of a pixel; as
    many in a tenth of its side leave them free by tens of pixels, and fit_matches then
    refuses rather than return that homography."""
    rng = np.random.default_rng(1)
    near_shape = (256, 256)
    H, far_shape = synth.random_view(rng, near_shape)
    near_spread = rng.uniform(0, 256, (60, 2))
    near_cluster = 100 + rng.uniform(0, 25, (60, 2))
    results = {}
    for name, near_pts in (("spread", near_spread), ("cluster", near_cluster)):
        far_pts = R.apply_homography(np.linalg.inv(H), near_pts)
        noisy = near_pts + rng.normal(0, 0.3, near_pts.shape)
        spread = R.corner_spread(H, R.subset_fits(far_pts, noisy), near_shape)
        results[name] = (far_pts, noisy, spread)
    assert results["spread"][2] < 0.5 and results["cluster"][2] > 0.03 * 256
    again = R.corner_spread(H, R.subset_fits(*results["cluster"][:2]), near_shape)
    assert again == results["cluster"][2]
    kw = dict(far_scale=np.eye(3), near_scale=np.eye(3), near_shape=near_shape,
              far_shape=far_shape, threshold_px=2.0, min_inliers=12)
    reg = R.fit_matches("sift", *results["spread"][:2], **kw)
    assert reg.details["corner_spread_px"] == pytest.approx(results["spread"][2], rel=0.5)
    with pytest.raises(R.RegistrationError, match=r"^sift: the \d+ matches that agree do not "
                       r"pin the homography down: .*registration=markers"):
        R.fit_matches("sift", *results["cluster"][:2], **kw)
    assert R.fit_matches("sift", *results["cluster"][:2], **kw, max_spread=None).inliers >= 12


def _tilted(q: tuple[float, float], shape: tuple[int, int]) -> np.ndarray:
    """A far -> near H: a zoom and turn, with near -> far perspective terms ``q`` (near
    coordinates centred, per half the long side)."""
    zoom = np.array([[280.0, -40, 600], [40, 280, 500], [0, 0, 1]])  # far px per unit
    tilt = np.array([[1.0, 0, 0], [0, 1, 0], [q[0], q[1], 1]])
    G = zoom @ tilt @ R.unit_frame(shape)  # near -> far
    return np.linalg.inv(G)


def test_perspective_prior_shrinks_only_what_the_matches_leave_free():
    """Matches in one corner of a 1024-px photo leave the perspective free: the least-
    squares fit extrapolates it to tens of pixels off at the far corners, and the prior
    (a hand-held tilt) takes much of that back, whether the truth is flat or tilted
    within the prior. Matches over the photo pin a strong perspective down, and the prior
    leaves it (within 0.05 px)."""
    shape = (1024, 1024)
    errors: dict[str, list[float]] = {"ls": [], "prior": [], "ls_t": [], "prior_t": []}
    for seed in range(20):
        rng = np.random.default_rng(seed)
        corner = rng.uniform(0, 800, 2)
        near = corner + rng.uniform(0, 220, (40, 2))
        for tag, q in (("", (0.0, 0.0)), ("_t", tuple(rng.normal(0, 0.02, 2)))):
            H = _tilted(q, shape)
            far = R.apply_homography(np.linalg.inv(H), near) + rng.normal(0, 0.7, near.shape)
            ls = cv2.findHomography(far, near, 0)[0]
            fit = R.perspective_prior(ls, R.subset_fits(far, near), shape, 0.02)
            errors["ls" + tag].append(R.corner_error(ls, H, shape))
            errors["prior" + tag].append(R.corner_error(fit, H, shape))
    mean = {k: float(np.mean(v)) for k, v in errors.items()}
    assert mean["ls"] > 10 and mean["prior"] < 0.6 * mean["ls"]
    assert mean["prior_t"] < 0.85 * mean["ls_t"]
    rng = np.random.default_rng(0)
    near = rng.uniform(0, 1024, (300, 2))
    H = _tilted((0.08, -0.06), shape)  # a phone's near shot tilted by 8 degrees
    far = R.apply_homography(np.linalg.inv(H), near) + rng.normal(0, 0.7, near.shape)
    ls = cv2.findHomography(far, near, 0)[0]
    fit = R.perspective_prior(ls, R.subset_fits(far, near), shape, 0.02)
    assert R.corner_error(fit, ls, shape) < 0.05 and R.corner_error(fit, H, shape) < 0.5


def test_tilted_cameras_keep_the_true_homography():
    """Cameras turned from looking straight down (nfp.testing.simulate.handheld_photos'
    ``tilts_deg``) change the photos by K R K^-1 each: the pair's H still brings the far
    photo's checkerboard onto the near one's, and the straight-down H no longer does."""
    board = (np.indices((256, 256)) // 16).sum(0) % 2
    d = torch.from_numpy(0.15 + 0.6 * board).float().expand(1, 3, 256, 256)
    m = SVBRDF.constant(d=0.5, r=0.6, s=0.04, size=256)
    m = SVBRDF(m.n, d.clone(), m.r, m.s)
    kw = dict(seed=5, zoom=0.6 * 10 / 2.414, exposure_drift=0.0)
    tilted = handheld_photos(m, 2.414, 10.0, tilts_deg=((3.0, -2.0), (2.0, 4.0)), **kw)
    straight = handheld_photos(m, 2.414, 10.0, **kw)
    assert R.corner_error(straight.H, tilted.H, (256, 256)) > 10

    def agreement(H: np.ndarray) -> float:
        near, far = (R.shading_free(x / 255.0) for x in (tilted.near, tilted.far))
        warped = cv2.warpPerspective(far, H, (256, 256))
        inside = cv2.warpPerspective(np.ones_like(far), H, (256, 256)) > 0.99
        return float(np.corrcoef(near[inside], warped[inside])[0, 1])

    assert agreement(tilted.H) > 0.9 > 0.5 > agreement(straight.H)
    with pytest.raises(ValueError, match="needs zoom"):
        handheld_photos(m, 2.414, 10.0, seed=0, tilts_deg=((1.0, 0.0), (0.0, 0.0)))


def test_homography_comes_back_at_full_resolution(bricks):
    """Detection at a third of the size still gives H in full-resolution pixels."""
    pair = make_pair(bricks, 11, shape=(768, 1024))
    reg = build("sift", max_side=384, refine_side=None)(pair.near, pair.far)
    assert R.corner_error(reg.H, pair.H, pair.near.shape) < 3.0
    reg = build("sift", max_side=384)(pair.near, pair.far)
    assert R.corner_error(reg.H, pair.H, pair.near.shape) < 0.5


def test_warp_to_near_and_its_mask():
    far = np.random.default_rng(0).random((40, 60, 3)).astype(np.float32)
    warped, valid = R.warp_to_near(far, np.eye(3), far.shape)
    np.testing.assert_allclose(warped, far, atol=1e-6)
    assert valid.all()
    shift = np.array([[1.0, 0, 10], [0, 1, 0], [0, 0, 1]])  # far x -> near x + 10
    warped, valid = R.warp_to_near(far, shift, (40, 80))
    assert not valid[:, :10].any() and valid[:, 10:70].all() and not valid[:, 70:].any()
    np.testing.assert_allclose(warped[:, 10:70], far, atol=1e-6)


def test_reprojection_rmse_and_corner_error():
    shift = np.array([[1.0, 0, 3], [0, 1, 4], [0, 0, 1]])
    pts = np.array([[0.0, 0], [10, 5], [7, 9]])
    assert R.reprojection_rmse(pts, pts + np.array([3, 4]), shift) == pytest.approx(0.0, abs=1e-9)
    assert R.reprojection_rmse(pts, pts, shift) == pytest.approx(5.0)
    assert R.corner_error(shift, np.eye(3), (50, 70)) == pytest.approx(5.0)


@pytest.mark.parametrize(("H", "why"), [
    (np.full((3, 3), np.nan), "not a finite"),
    (np.diag([1.0, 1e-12, 1.0]), "singular"),
    (np.array([[-1.0, 0, 99], [0, 1, 0], [0, 0, 1]]), "mirror"),
    (np.array([[1.0, 0, 0], [0, 1, 0], [0.02, 0, 1]]), "horizon"),
    (np.diag([20.0, 20.0, 1.0]), "scale change"),
    (np.array([[1.0, 0, 90], [0, 1, 0], [0, 0, 1]]), "inside the far photo"),
])
def test_check_homography_rejects_degenerate(H, why):
    with pytest.raises(R.RegistrationError, match=why) as info:
        R.check_homography(H, (100, 100), (100, 100), "sift")
    assert info.value.method == "sift" and "degenerate homography" in info.value.reason


def test_fit_matches_says_a_degenerate_consensus_is_chance():
    """Matches that agree only on an impossible homography (here one that puts the near
    photo's corners past the far photo's horizon, as wrong matches of a glossy sample
    agree by chance) are refused with what to do."""
    rng = np.random.default_rng(0)
    far = rng.uniform(0, 40, (40, 2))
    near = R.apply_homography(np.array([[1.0, 0, 0], [0, 1, 0], [0.02, 0, 1]]), far)
    with pytest.raises(R.RegistrationError, match=r"^sift: the 40 of 40 matches that agree "
                       r"give a degenerate homography: .*horizon.*by chance.*registration="
                       r"markers") as info:
        R.fit_matches("sift", far, near, far_scale=np.eye(3), near_scale=np.eye(3),
                      near_shape=(100, 100), far_shape=(100, 100), threshold_px=2.0,
                      min_inliers=12)
    assert str(info.value).count("registration=markers") == 1


def test_registration_json_round_trip(wood):
    pair = make_pair(wood, 2)
    reg = build("sift")(pair.near, pair.far)
    data = json.loads(json.dumps(reg.to_json()))
    assert {"H", "method", "inliers", "rmse_px", "matches", "refine"} <= data.keys()
    back = R.Registration.from_json(data)
    np.testing.assert_allclose(back.H, reg.H)
    assert (back.method, back.inliers, back.rmse_px) == ("sift", reg.inliers, reg.rmse_px)
    assert back.details == reg.details
    with pytest.raises(ValueError, match="may not use"):
        R.Registration(np.eye(3), "x", 0, 0.0, {"H": 1})


# ---- sift ----------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1])
def test_sift_recovers_far_to_near(bricks, wood, seed):
    pair = make_pair((bricks, wood)[seed], seed)
    reg = build("sift")(pair.near, pair.far)
    assert reg.method == "sift" and reg.inliers >= 12 and reg.rmse_px < 1.5
    assert R.corner_error(reg.H, pair.H, SHAPE) < 1.0
    # H maps far -> near: the inverse is far off, and the warped far photo is the near one.
    assert R.corner_error(np.linalg.inv(reg.H), pair.H, SHAPE) > 20
    warped, valid = R.warp_to_near(pair.far, reg.H, SHAPE)
    assert valid.mean() > 0.95
    a, b = R.to_gray8(pair.near)[valid].astype(float), R.to_gray8(warped)[valid].astype(float)
    assert np.corrcoef(a, b)[0, 1] > 0.9


def test_sift_on_a_deschaintre_rendering(deschaintre_files):
    panel = load_deschaintre_panels(deschaintre_files[-1])["rendering"] ** 2.2
    pair = make_pair(panel, 5)
    reg = build("sift")(pair.near, pair.far)
    assert R.corner_error(reg.H, pair.H, SHAPE) < 1.0


def test_sift_refuses_blank_and_unrelated_photos(bricks, wood):
    blank = np.full((*SHAPE, 3), 0.3, np.float32)
    pair = make_pair(wood, 3)
    with pytest.raises(R.RegistrationError, match=r"^sift: too few keypoints \(near 0") as e:
        build("sift")(blank, pair.far)
    assert e.value.method == "sift"
    other = make_pair(bricks, 4)
    with pytest.raises(R.RegistrationError, match=r"^sift: only .*need >= 12") as e:
        build("sift")(pair.near, other.far)
    assert "plain sample" not in str(e.value)


def test_sift_says_how_to_register_a_plain_sample():
    """A uniform sample's photos (its flash highlight alone) give sift nothing to match;
    the message names the registrations that do not need texture (a textured pair that
    fails for another reason does not get it: the test above)."""
    from nfp.physics.render import capture_pair

    near, far = (t[0].permute(1, 2, 0).numpy() for t in
                 capture_pair(SVBRDF.constant(d=0.3, r=0.3, s=0.04, size=256), 2.414, 10.0))
    with pytest.raises(R.RegistrationError, match=r"plain sample .*registration=markers"):
        build("sift")(near, far * 8)


@pytest.mark.parametrize(("prefix", "seed", "wrong"), [
    ("0000024;", 4, True),  # tiles: 12 agreeing matches, 81 px off at the corners
    ("0000016;", 8, True),  # bricks: 16, in one area, 12 px off
    ("0000016;", 6, False),  # bricks: 25 over the sample, right
])
def test_sift_refuses_what_its_matches_do_not_pin_down(deschaintre_files, prefix, seed, wrong):
    """Simulated phone pairs of 288-px files, lit as flash photos: a homography its
    matches leave free is refused rather than returned; one they pin down is kept. The
    perspective prior alone takes back most of what such matches extrapolate."""
    material = load_deschaintre(next(f for f in deschaintre_files if f.name.startswith(prefix)))
    sim = handheld_photos(material, 2.414, 10.0, seed=seed, zoom=0.6 * 10 / 2.414,
                          exposure_drift=0.0)
    near, far = ((x / 255.0) ** 2.2 for x in (sim.near, sim.far))
    unchecked = build("sift", max_corner_spread=None, perspective_std=None,
                      images=["plain"])(near, far)
    assert (R.corner_error(unchecked.H, sim.H, near.shape) > 10) == wrong
    prior = build("sift", max_corner_spread=None, images=["plain"])(near, far)
    assert R.corner_error(prior.H, sim.H, near.shape) < 5
    assert (prior.details["perspective_prior_moved_px"] > 5) == wrong
    if wrong:
        with pytest.raises(R.RegistrationError, match="do not pin the homography down"):
            build("sift", images=["plain"])(near, far)
        if prefix == "0000024;":  # the shading-free images fail too: the advice said once
            with pytest.raises(R.RegistrationError, match="on flat images: ") as e:
                build("sift")(near, far)
            assert str(e.value).count("registration=markers") == 1
    else:
        reg = build("sift", images=["plain"])(near, far)
        assert R.corner_error(reg.H, sim.H, near.shape) < 3
        assert reg.details["corner_spread_px"] < 0.03 * 288


def test_sift_is_a_function_of_the_photos(shared_dir, deschaintre_files):
    """OpenCV's robust estimator and FLANN's trees draw from a global RNG: a flash pair of
    the registration benchmark on which unseeded runs gave 2.3 and 92 px in turn
    registers the same whatever ran before."""
    bench = load_script("registration")
    material = bench.materials(shared_dir, 11)[10]
    cfg = compose_config(["noise=handheld"])
    pair, _ = bench.flash_pair(material, 1024, cfg.capture, cfg.noise, [0, 10, 9])
    sift = build("sift", refine_side=None)
    first = sift(pair.near, pair.far).H
    cv2.setRNGSeed(12345)
    cv2.randu(np.zeros((64, 64), np.float32), 0, 1)  # whatever else draws from the RNG
    assert np.array_equal(sift(pair.near, pair.far).H, first)
    assert R.corner_error(first, pair.H, pair.near.shape) < 5


def test_sift_tries_shading_free_images_when_the_plain_ones_fail(deschaintre_files):
    """A phone pair whose near flash lights the centre far brighter than the rest: the
    plain grey images give too few agreeing matches, the shading-free ones register it."""
    material = load_deschaintre(next(f for f in deschaintre_files if f.name.startswith(
        "0000014;")))
    sim = handheld_photos(material, 2.414, 10.0, seed=0, zoom=0.6 * 10 / 2.414,
                          exposure_drift=0.0)
    near, far = ((x / 255.0) ** 2.2 for x in (sim.near, sim.far))
    with pytest.raises(R.RegistrationError):
        build("sift", images=["plain"])(near, far)
    reg = build("sift")(near, far)
    assert reg.details["images"] == "flat" and len(reg.details["images_failed"]) == 1
    assert R.corner_error(reg.H, sim.H, near.shape) < 2
    assert build("sift", images="flat")(near, far).details["images"] == "flat"
    with pytest.raises(ConfigError, match="images must be a non-empty list of plain, flat"):
        build("sift", images=["grey"])


def test_shading_free_removes_exposure_and_falloff(wood):
    """Under a darker exposure and a flash falloff to a quarter at the corners, the
    shading-free images of a texture still correlate at 0.99; the plain grey ones at
    0.71."""
    yy, xx = np.mgrid[0:256, 0:256] / 255.0 - 0.5
    falloff = (1 / (1 + 3 * (xx**2 + yy**2)) ** 1.5)[..., None].astype(np.float32)
    lit = wood * 0.3 * falloff

    def corr(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.corrcoef(a.ravel().astype(float), b.ravel().astype(float))[0, 1])
    assert corr(R.shading_free(wood), R.shading_free(lit)) > 0.98
    assert corr(R.flat_gray8(wood), R.flat_gray8(lit)) > 0.98
    assert corr(R.to_gray8(wood), R.to_gray8(lit)) < 0.8
    assert R.flat_gray8(lit).dtype == np.uint8


def test_sift_lowers_the_contrast_threshold_for_faint_textures(wood):
    faint = wood.mean() + 0.3 * (wood - wood.mean())
    pair = make_pair(faint, 12)
    with pytest.raises(R.RegistrationError, match="too few keypoints"):
        build("sift", contrast_thresholds=[0.04], images=["plain"])(pair.near, pair.far)
    reg = build("sift")(pair.near, pair.far)
    assert reg.details["contrast_threshold"] == 0.01
    assert R.corner_error(reg.H, pair.H, SHAPE) < 1.0


def test_sift_config_is_checked():
    with pytest.raises(ConfigError, match="ratio"):
        build("sift", ratio=1.5)
    with pytest.raises(ConfigError, match="contrast_thresholds"):
        build("sift", contrast_thresholds=[])
    with pytest.raises(ConfigError, match="its parameters are"):
        build("sift", unknown=1)
    for bad in (0, -0.02, "wide"):
        with pytest.raises(ConfigError, match="perspective_std must be a positive number"):
            build("sift", perspective_std=bad)
    assert build("sift", perspective_std=None).perspective_std is None


# ---- markers, corner_box -----------------------------------------------------------
def test_markers_recover_far_to_near(bricks):
    pair = make_pair(bricks, 6, shape=(480, 640), scene="markers")
    reg = build("markers")(pair.near, pair.far)
    assert reg.details["marker_ids"] == list(range(8)) and reg.inliers >= 28
    assert R.corner_error(reg.H, pair.H, pair.near.shape) < 0.5


def test_markers_error_lists_the_ids_seen(bricks):
    pair = make_pair(bricks, 7, scene="markers")
    with pytest.raises(R.RegistrationError, match=r"near ids: \[\], far ids: \[0, 1, 2"):
        build("markers")(synth.fit_texture(bricks, SHAPE), pair.far)
    with pytest.raises(R.RegistrationError, match=r"DICT_4X4_50.*far ids: \[\]"):
        build("markers", dictionary="DICT_4X4_50")(pair.near, pair.far)
    with pytest.raises(ConfigError, match="DICT_APRILTAG_36h11"):
        build("markers", dictionary="DICT_NOPE")


@pytest.mark.parametrize("scene", ["frame-dark-0", "frame-dark-20", "frame-light-0"])
def test_corner_box_recovers_far_to_near(wood, scene):
    pair = make_pair(wood, 8, scene=scene, scale=(0.7, 1.4))
    reg = build("corner_box", frame=scene.split("-")[1])(pair.near, pair.far)
    assert reg.method == "corner_box" and reg.inliers == 4
    assert R.corner_error(reg.H, pair.H, SHAPE) < 1.0
    seen = reg.details["near_frame_sides"]
    assert seen == ([] if scene.endswith("-0") else ["top", "right", "bottom", "left"])


def test_corner_box_without_a_frame_fails_clearly(wood):
    pair = make_pair(wood, 9)
    with pytest.raises(R.RegistrationError, match=r"^corner_box: far photo: "):
        build("corner_box")(pair.near, np.full_like(pair.far, 0.4))


def test_corner_box_refuses_a_frame_that_does_not_contrast(wood):
    """Sample edges as dark as the frame: an error, never a wrong homography."""
    rng = np.random.default_rng(8)
    H, far_shape = synth.random_view(rng, SHAPE, scale=(0.7, 1.4))
    pad = max(synth.preimage_pad(H, far_shape, SHAPE), 64)
    sample = synth.fit_texture(wood, SHAPE) * synth.flash_falloff(SHAPE, 0.6, SHAPE[1] / 2)
    pair = synth.synthetic_pair(synth.framed_scene(sample, pad, rng, frame_px=48), pad, SHAPE, H,
                            far_shape, rng)
    with pytest.raises(R.RegistrationError, match="does the frame contrast with the sample"):
        build("corner_box")(pair.near, pair.far)


def test_order_corners_starts_top_left():
    order_corners = inspect.getmodule(registry.get("registration", "corner_box")).order_corners
    quad = np.array([[90.0, 10], [100, 95], [5, 100], [0, 0]])  # TR, BR, BL, TL
    np.testing.assert_array_equal(order_corners(quad), quad[[3, 0, 1, 2]])


# ---- auto --------------------------------------------------------------------------
def test_auto_records_what_it_tried(wood):
    pair = make_pair(wood, 10)
    reg = build("auto", chain={"markers": {"name": "markers"},
                               "sift": {"name": "sift", "ratio": 0.8}})(pair.near, pair.far)
    assert reg.method == "sift"
    tried = reg.details["tried"]
    assert [t["method"] for t in tried] == ["markers", "sift"]
    assert not tried[0]["ok"] and "near ids" in tried[0]["reason"] and tried[1]["ok"]
    assert json.loads(json.dumps(reg.to_json()))["tried"] == tried


def test_auto_error_lists_every_reason(auto):
    blank = np.full((*SHAPE, 3), 0.3, np.float32)
    with pytest.raises(R.RegistrationError) as info:
        auto(blank, blank)
    msg = str(info.value)
    assert msg.startswith("auto: every method failed: none: the pair is not aligned as given; "
                          "sift: too few keypoints")
    assert "; markers: 0 DICT_APRILTAG_36h11 marker(s)" in msg and "; corner_box: far photo" in msg
    with pytest.raises(ConfigError, match="not auto itself"):
        build("auto", chain={"sift": {"name": "sift"}, "again": {"name": "auto"}})
    with pytest.raises(NfpError, match="unknown registration 'nope'"):
        build("auto", chain={"nope": {"name": "nope"}})
    with pytest.raises(ConfigError, match="chain must map labels to registration configs"):
        build("auto", chain=["sift"])


def test_auto_chain_members_are_the_methods_configs():
    """registration=auto composes conf/registration/NAME.yaml into its chain: overrides of
    a member reach the plugin auto builds, and a member can be dropped."""
    cfg = configured("registration=auto", "registration.chain.sift.ratio=0.5",
                     "registration.chain.markers.dictionary=DICT_4X4_50",
                     "~registration.chain.corner_box")
    assert cfg["chain"]["sift"] == {**configured("registration=sift"), "ratio": 0.5}
    members = dict(registry.build("registration", cfg).chain)
    assert list(members) == ["sift", "markers"]
    assert members["sift"].ratio == 0.5
    assert members["markers"].dictionary == "DICT_4X4_50"


# ---- pre-aligned pairs -------------------------------------------------------------
def rendered_pair(seed: int, size: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """The ideal near/far capture of a procedural material on one pixel grid, as 8-bit
    photos store it (linear ``(size, size, 3)``)."""
    from nfp.physics.render import capture_pair

    svbrdf = registry.build("material", {"name": "procedural", "seed": seed})(0, size)
    shots = capture_pair(svbrdf, 2.414, 10.0, 16.0)

    def photo(t: torch.Tensor) -> np.ndarray:
        enc = np.round(t[0].clamp(0, 1).permute(1, 2, 0).numpy() ** (1 / 2.2) * 255) / 255
        return (enc**2.2).astype(np.float32)
    return photo(shots[0]), photo(shots[1])


def rotated(img: np.ndarray, degrees: float) -> np.ndarray:
    h, w = img.shape[:2]
    m = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), degrees, 1.0)
    return cv2.warpAffine(img, m, (w, h), borderMode=cv2.BORDER_REFLECT)


# Seeds 3, 5, 7 and 11 are smooth samples on which ECC finds no fit (only the correlation
# speaks) and SIFT finds too few matches; on the others both work.
@pytest.mark.parametrize("seed", range(12))
def test_auto_keeps_the_identity_of_aligned_pairs_only(seed, auto):
    near, far = rendered_pair(seed)
    reg = auto(near, far)
    assert reg.method == "none" and np.array_equal(reg.H, np.eye(3))
    assert reg.details["tried"][0]["ok"]
    for moved in (np.roll(far, 3, axis=1), np.roll(far, 1, axis=0), rotated(far, 2.0)):
        agreement = R.identity_agreement(near, moved)
        assert not agreement.agrees(0.25, 1.0), agreement
    if seed in (0, 4):  # the chain then registers it (not the identity)
        reg = auto(near, rotated(far, 2.0))
        assert reg.method == "sift" and not reg.details["tried"][0]["ok"]


def test_registration_none_is_the_identity_of_one_pixel_grid():
    near, far = rendered_pair(2)
    reg = build("none")(near, far)
    assert reg.method == "none" and np.array_equal(reg.H, np.eye(3))
    assert reg.details["agreement"]["correlation"] > 0.25
    json.dumps(reg.to_json())
    with pytest.raises(R.RegistrationError, match=r"differ in size \(near 256x256, far 96x256\)"):
        build("none")(near, far[:, :96])


# ---- loftr -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def random_loftr_ckpt(tmp_path_factory) -> Path:
    """A randomly initialised LoFTR saved like kornia's pretrained files."""
    from kornia.feature import LoFTR

    path = tmp_path_factory.mktemp("loftr") / "random.ckpt"
    torch.manual_seed(0)
    torch.save({"state_dict": LoFTR(pretrained=None).state_dict()}, path)
    return path


def _first_param(model: torch.nn.Module) -> torch.Tensor:
    return next(iter(model.state_dict().values()))


def test_loftr_missing_weights_names_the_file(tmp_path, monkeypatch):
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path))
    loftr = build("loftr")  # building never loads (nor downloads) anything
    expected = tmp_path / "checkpoints" / "loftr_outdoor.ckpt"
    with pytest.raises(R.RegistrationError, match="weights not found") as info:
        loftr(np.zeros((64, 64, 3), np.float32), np.zeros((64, 64, 3), np.float32))
    assert str(expected) in str(info.value) and "registration.weights=PATH" in str(info.value)
    assert not expected.exists()
    with pytest.raises(ConfigError, match="outdoor"):
        build("loftr", pretrained="nope")


def test_loftr_loads_weights_from_path_and_hub(random_loftr_ckpt, tmp_path, monkeypatch):
    state = torch.load(random_loftr_ckpt, weights_only=True)["state_dict"]
    model = build("loftr", weights=str(random_loftr_ckpt), device="cpu").model()
    assert not model.training
    torch.testing.assert_close(_first_param(model), next(iter(state.values())))
    hub = tmp_path / "hub"
    (hub / "checkpoints").mkdir(parents=True)
    (hub / "checkpoints" / "loftr_indoor.ckpt").symlink_to(random_loftr_ckpt)
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(hub))
    model = build("loftr", pretrained="indoor", device="cpu").model()
    torch.testing.assert_close(_first_param(model), next(iter(state.values())))
    bad = tmp_path / "bad.ckpt"
    torch.save({"state_dict": {"nope": torch.zeros(1)}}, bad)
    with pytest.raises(InputError, match="not a LoFTR checkpoint"):
        build("loftr", weights=str(bad)).model()


def test_loftr_forward_runs_on_a_tiny_pair(random_loftr_ckpt, wood):
    """Random weights match nothing meaningful: only the plumbing is checked."""
    loftr = build("loftr", weights=str(random_loftr_ckpt), device="cpu", max_side=96,
                  min_inliers=4, refine_side=None)
    near = synth.fit_texture(wood, (96, 128))
    try:
        reg = loftr(near, cv2.resize(near, (120, 90)))
    except R.RegistrationError as e:
        assert e.method == "loftr"
    else:
        assert reg.method == "loftr" and reg.H.shape == (3, 3)


# ---- configs -----------------------------------------------------------------------
@pytest.mark.parametrize("name", ["sift", "loftr", "corner_box", "markers", "auto", "none"])
def test_config_lists_every_parameter_with_a_comment(name):
    text = (CONF / f"{name}.yaml").read_text()
    cfg = configured(f"registration={name}")  # auto's chain: its defaults list
    assert cfg["name"] == name == yaml.safe_load(text)["name"]
    build(**cfg)  # the registry checks the keys against the constructor
    for line in text.split("_self_")[-1].splitlines():
        if line and not line.startswith(("#", "name:")):
            assert " # " in line, line
    params = set(inspect.signature(registry.get("registration", name)).parameters)
    assert params == set(cfg) - {"name"}
