"""Real-capture photos: decoding, EXIF orientation and exposure, quality checks, squares."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image, ImageOps

from nfp.capture import quality as qc
from nfp.capture.pairs import material_square, measured_kl
from nfp.errors import InputError
from nfp.io import write_exr, write_png
from nfp.io.photos import Photo, apply_orientation, exposure_ratio, load_photo
from nfp.physics.relation import flat_cosines


def gradient(h: int = 6, w: int = 9) -> np.ndarray:
    """An asymmetric test image ``(h, w, 3)`` uint8: every orientation looks different."""
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([x * 255 // (w - 1), y * 255 // (h - 1), (x * y) % 256], -1).astype(np.uint8)


@pytest.mark.parametrize("orientation", range(1, 9))
def test_exif_orientation_matches_pillow(tmp_path, orientation):
    img = Image.fromarray(gradient())
    exif = Image.Exif()
    exif[274] = orientation
    path = tmp_path / f"o{orientation}.jpg"
    img.save(path, exif=exif.tobytes(), quality=100, subsampling=0)
    with Image.open(path) as im:
        expected = np.asarray(ImageOps.exif_transpose(im)).astype(np.float32) / 255
    photo = load_photo(path, gamma=1.0)
    assert photo.linear.shape == expected.shape
    np.testing.assert_allclose(photo.linear, expected, atol=1e-6)
    assert (orientation != 1) == any("orientation" in n for n in photo.notes)


def test_apply_orientation_shapes():
    a = gradient()
    for o in (5, 6, 7, 8):
        assert apply_orientation(a, o).shape == (9, 6, 3)
    assert np.array_equal(apply_orientation(apply_orientation(a, 6), 8), a)


def test_srgb_files_are_decoded_and_exr_is_linear(tmp_path):
    level = np.full((4, 4, 3), 0.5, np.float32)
    write_png(tmp_path / "p.png", level, bits=16)
    write_exr(tmp_path / "p.exr", level)
    assert load_photo(tmp_path / "p.png").linear[0, 0, 0] == pytest.approx(0.5**2.2, rel=1e-4)
    assert load_photo(tmp_path / "p.exr").linear[0, 0, 0] == pytest.approx(0.5)


def test_grayscale_and_alpha_become_rgb(tmp_path):
    write_png(tmp_path / "g.png", np.full((4, 5), 0.25, np.float32), bits=8)
    rgba = np.concatenate([np.full((4, 5, 3), 0.5), np.full((4, 5, 1), 0.5)], -1)
    write_png(tmp_path / "a.png", rgba.astype(np.float32), bits=8)
    g, a = load_photo(tmp_path / "g.png"), load_photo(tmp_path / "a.png")
    assert g.linear.shape == a.linear.shape == (4, 5, 3)
    assert any("grayscale" in n for n in g.notes) and any("alpha" in n for n in a.notes)


def test_exposure_ratio_from_exif(tmp_path):
    def shot(name: str, t: float, iso: int) -> Photo:
        exif = Image.Exif()
        sub = exif.get_ifd(0x8769)
        sub[33434], sub[33437], sub[34855] = t, 2.0, iso
        path = tmp_path / name
        Image.fromarray(gradient()).save(path, exif=exif.tobytes())
        return load_photo(path)
    near, far = shot("n.jpg", 1 / 100, 100), shot("f.jpg", 1 / 50, 400)
    ratio, source = exposure_ratio(near, far)
    assert ratio == pytest.approx((1 / 100 * 100) / (1 / 50 * 400))
    assert "EXIF" in source
    bare = load_photo(tmp_path / "n.jpg")
    bare.exif.pop("iso")
    ratio, source = exposure_ratio(bare, far, 3.0)
    assert ratio == 3.0 and "configuration" in source


def test_bad_photo_files_name_the_file(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        load_photo(tmp_path / "missing.jpg")
    bad = tmp_path / "cut.jpg"
    bad.write_bytes(b"\xff\xd8\xff\xe0 not really a jpeg")
    with pytest.raises(InputError, match=r"cut\.jpg"):
        load_photo(bad)


Q = qc.QualityConfig()


def test_saturation_and_darkness_levels():
    burnt = np.ones((32, 32, 3), np.float32)
    assert qc.saturation("near", burnt, Q).level == "error"
    some = np.full((32, 32, 3), 0.3, np.float32)
    some[:8, :8] = 1.0
    assert qc.saturation("near", some, Q).level == "warn"
    assert qc.saturation("near", np.full((32, 32, 3), 0.3, np.float32), Q).level == "ok"
    assert qc.darkness("far", np.zeros((32, 32, 3), np.float32), Q).level == "error"
    assert qc.darkness("far", np.full((32, 32, 3), 1e-4, np.float32), Q).level == "warn"
    with pytest.raises(InputError, match="re-shoot"):
        qc.raise_on_errors([qc.saturation("near", burnt, Q)], "pair")


def test_highlight_and_blur_checks():
    from nfp.physics.render import colocated
    from nfp.physics.svbrdf import SVBRDF
    m = SVBRDF.constant(d=0.5, r=0.4, s=0.04, size=128)
    m.d[..., :, ::16] = 0.05  # dark stripes: an albedo pattern the check must ignore
    far = colocated(m, (0.0, 0.0, 10.0))[0].permute(1, 2, 0).numpy()
    for pos, level in (((0.0, 0.0, 2.414), "ok"), ((0.7, 0.5, 2.414), "warn")):
        near = colocated(m, pos)[0].clamp(0, 1).permute(1, 2, 0).numpy()
        assert qc.highlight_offset(near, far, Q).level == level, pos
    rng = np.random.default_rng(0)
    sharp = rng.random((256, 256, 3)).astype(np.float32)
    import cv2
    blurred = cv2.GaussianBlur(sharp, (0, 0), 8)
    assert qc.sharpness("near", sharp, Q).value > 5 * qc.sharpness("near", blurred, Q).value
    assert qc.sharpness("near", blurred, Q).level == "warn"


def test_similarity_tells_materials_apart():
    rng = np.random.default_rng(1)
    import cv2
    tex = cv2.GaussianBlur(rng.random((256, 256)).astype(np.float32), (0, 0), 2)[..., None]
    a = np.repeat(0.2 + tex, 3, -1)
    lit = a * np.linspace(0.5, 1.5, 256, dtype=np.float32)[None, :, None]  # other lighting
    other = np.repeat(0.2 + cv2.GaussianBlur(rng.random((256, 256)).astype(np.float32),
                                             (0, 0), 2)[..., None], 3, -1)
    valid = np.ones((256, 256), bool)
    assert qc.similarity(a, lit, valid, Q).level == "ok"
    assert qc.similarity(a, other, valid, Q).level == "error"


def test_similarity_holds_for_relief_lit_from_elsewhere():
    # Procedural validation material 7 under the near flash (beside most of its bumps)
    # and the far one (above them): its band-passed structure anti-correlates (-0.25),
    # its edges do not move. Material 6's far photo is still refused.
    from nfp.app.loading import subset_config
    from nfp.evaluation.protocol import as_material
    from nfp.learn.data import dataset
    from nfp.physics.render import colocated

    ds = dataset(subset_config("val", 8, "ideal", []), "val", 256)

    def shot(i: int, h: float, gain: float) -> np.ndarray:
        img = colocated(as_material(ds[i]["maps"]), (0.0, 0.0, h))[0] * gain
        return img.clamp(0, 1).permute(1, 2, 0).numpy()

    near, valid = shot(7, 2.414, 1.0), np.ones((256, 256), bool)
    same = qc.similarity(near, shot(7, 10.0, 8.0), valid, Q)
    assert same.level == "ok" and same.value > 0.25
    assert qc.similarity(near, shot(6, 10.0, 8.0), valid, Q).level == "error"


def test_kl_check_against_expected():
    assert qc.kl_consistency(17.0, 17.2, Q).level == "ok"
    assert qc.kl_consistency(5.0, 17.2, Q).level == "warn"


def test_measured_kl_is_exact_on_a_flat_diffuse_pair():
    from nfp.physics.render import capture_pair
    from nfp.physics.svbrdf import SVBRDF
    m = SVBRDF.constant(d=0.3, r=0.9, s=0.0, size=64)
    near, far = capture_pair(m, 3.0, 9.0, 16.0)
    cos_n, cos_f, _ = flat_cosines(64, 64, 3.0, 9.0)
    kl = measured_kl(near, far, cos_n / cos_f)
    assert kl == pytest.approx((9.0 / 3.0) ** 2, rel=2e-3)


def test_measured_kl_holds_for_a_glossy_pair():
    # A glossy material: off the centre the specular lobes of the two shots differ, so a
    # ratio over the whole image is off by 3x (the K_L check warned on our own renders).
    from nfp.physics.render import capture_pair
    from nfp.physics.svbrdf import SVBRDF
    cos_n, cos_f, _ = flat_cosines(256, 256, 2.414, 10.0)
    for d, r, s, measurable in ((0.3, 0.6, 0.04, True), (0.02, 0.4, 0.1, True),
                                (0.05, 0.5, 0.3, False), (0.05, 0.2, 0.02, False)):
        near, far = capture_pair(SVBRDF.constant(d=d, r=r, s=s, size=256), 2.414, 10.0, 16.0)
        kl = measured_kl(near.clamp(0, 1), far.clamp(0, 1), cos_n / cos_f)
        if measurable:
            assert kl == pytest.approx((10.0 / 2.414) ** 2, rel=0.1)
        else:  # the highlight saturates a wide disc: no honest measure, no false warning
            assert math.isnan(kl) and qc.kl_consistency(kl, 17.16, Q).level == "ok"


def test_material_square_is_centred_and_valid():
    valid = np.zeros((100, 160), bool)
    valid[10:95, 30:150] = True
    x0, y0, side = material_square(valid)
    assert valid[y0:y0 + side, x0:x0 + side].all()
    assert abs((x0 + side / 2) - 80) <= 1 and abs((y0 + side / 2) - 50) <= 1
    assert side == 80  # limited by the top edge: rows 10..89 around the centre row 50
    assert material_square(np.ones((40, 60), bool)) == (10, 0, 40)
