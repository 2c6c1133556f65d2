"""``nfp.capture.heights``: the shots' heights from EXIF focal lengths and the registration."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from nfp.capture.heights import (
    capture_heights,
    focal_px,
    homography_scale,
    measure_heights,
)
from nfp.errors import ConfigError, InputError
from nfp.io.photos import Photo
from nfp.testing.simulate import camera_view


def photo(name: str, side: int = 256, **exif: float) -> Photo:
    return Photo(Path(name), np.zeros((side, side, 3), np.float32), dict(exif))


def test_focal_length_in_pixels_from_the_35mm_equivalent():
    # A 35-mm equivalent is across the 36 x 24 mm frame's diagonal (43.27 mm): a photo
    # whose diagonal is 4327 px at 43.27 mm equivalent has a focal length of 4327 px.
    p = Photo(Path("p.jpg"), np.zeros((2400, 3600, 3), np.float32),
              {"focal_35mm": math.hypot(36, 24)})
    assert focal_px(p) == pytest.approx(math.hypot(3600, 2400))
    assert focal_px(photo("none.jpg")) is None


def test_homography_scale_of_a_similarity_and_of_a_perspective_map():
    a = math.radians(25)
    sim = np.array([[2 * math.cos(a), -2 * math.sin(a), 40.0],
                    [2 * math.sin(a), 2 * math.cos(a), -7.0], [0.0, 0.0, 1.0]])
    assert homography_scale(sim, (100.0, 80.0)) == pytest.approx(2.0)
    H = np.array([[1.3, 0.1, 5.0], [-0.05, 1.1, 3.0], [4e-4, -2e-4, 1.0]])
    point, eps = np.array([120.0, 90.0]), 1e-3

    def to_far(p: np.ndarray) -> np.ndarray:
        v = np.linalg.solve(H, np.r_[p, 1.0])
        return v[:2] / v[2]

    # the area a small near square came from: its inverse is the near/far area ratio
    far = [to_far(point + d) for d in ((0, 0), (eps, 0), (0, eps))]
    (ax, ay), (bx, by) = far[1] - far[0], far[2] - far[0]
    area = abs(ax * by - ay * bx)
    assert homography_scale(H, tuple(point)) == pytest.approx(math.sqrt(eps**2 / area),
                                                              rel=1e-5)


@pytest.mark.parametrize("z_far, zoom", [(10.0, 2.5), (8.0, 1.0), (12.0, 3.4)])
def test_heights_of_a_camera_framed_pair(z_far, zoom):
    # The simulator's camera framing with the integer focal lengths EXIF stores.
    H, (f_near, f_far), side = camera_view(np.random.default_rng(0), 256, 2.414, z_far, zoom)
    near = photo("near.jpg", focal_35mm=f_near)
    far = photo("far.jpg", side, focal_35mm=f_far)
    found, why = measure_heights(near, far, H, (0, 0, 256))
    assert found is not None, why
    # the far camera's focal length is the one its EXIF records: its height comes back
    # exactly; the near one carries the rounding of the near focal length
    assert found.far == pytest.approx(z_far, rel=1e-9)
    assert found.near == pytest.approx(2.414, rel=0.015)
    # the sample spans about as many pixels in both photos
    assert found.scale == pytest.approx(1.0, rel=0.05)


def project(corners: np.ndarray, camera: np.ndarray, f_px: float, roll_deg: float,
            shape: tuple[int, int]) -> np.ndarray:
    """Pixels ``(N, 2)`` of points ``(N, 2)`` of the plane z = 0 seen by a pinhole camera
    at ``camera`` ``(3,)`` looking straight down, rolled, its axis at the image centre."""
    h, w = shape
    a = math.radians(roll_deg)
    rel = corners - camera[:2]
    rot = rel @ np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])
    # image x right, image y down: the plane's y axis points up the image
    return np.c_[(w - 1) / 2 + f_px * rot[:, 0] / camera[2],
                 (h - 1) / 2 - f_px * rot[:, 1] / camera[2]]


def test_heights_of_an_independent_pinhole_model():
    # Two cameras built from their poses, not from the simulator: a 4:3 near photo whose
    # short side frames the square, and a portrait far photo of other pixel dimensions
    # from 3x the focal length, offset sideways and rolled. The homography comes from the
    # square's projected corners.
    corners = np.array([[-1.0, 1.0], [1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]])
    z_n, z_f = 2.2, 9.3
    near_shape, far_shape = (3000, 4000), (4032, 3024)
    f_n = z_n * (near_shape[0] - 1) / 2
    f_f = 3 * f_n * math.hypot(*far_shape) / math.hypot(*near_shape)  # 3x the 35-mm focal
    near_px = project(corners, np.array([0.0, 0.0, z_n]), f_n, 0.0, near_shape)
    far_px = project(corners, np.array([0.15, -0.1, z_f]), f_f, 17.0, far_shape)
    H = cv2.getPerspectiveTransform(far_px.astype(np.float32), near_px.astype(np.float32))
    diag_mm = math.hypot(36, 24)
    near = Photo(Path("n.jpg"), np.zeros((*near_shape, 3), np.float32),
                 {"focal_35mm": f_n * diag_mm / math.hypot(*near_shape)})
    far = Photo(Path("f.jpg"), np.zeros((*far_shape, 3), np.float32),
                {"focal_35mm": f_f * diag_mm / math.hypot(*far_shape)})
    side = round(float(near_px[1, 0] - near_px[0, 0]))  # the square's side in near pixels
    x0 = round(float(near_px[0, 0]))
    found, why = measure_heights(near, far, H, (x0, 0, side))
    assert found is not None, why
    assert found.near == pytest.approx(z_n, rel=2e-3)
    assert found.far == pytest.approx(z_f, rel=2e-3)


def test_a_smaller_material_square_is_a_higher_near_shot():
    # The heights are in half sides of the square cut from the near photo: half as wide,
    # twice as high.
    H, (f_near, f_far), side = camera_view(np.random.default_rng(0), 256, 2.414, 10.0, 2.5)
    near = photo("near.jpg", focal_35mm=f_near)
    far = photo("far.jpg", side, focal_35mm=f_far)
    whole, _ = measure_heights(near, far, H, (0, 0, 256))
    half, _ = measure_heights(near, far, H, (64, 64, 128))
    assert half.near == pytest.approx(2 * whole.near)
    assert half.far / half.near == pytest.approx(whole.far / whole.near, rel=1e-9)


def test_what_cannot_be_measured_says_why():
    H = np.diag([4.0, 4.0, 1.0])
    found, why = measure_heights(photo("n.jpg", focal_35mm=37), photo("f.jpg"), H, (0, 0, 256))
    assert found is None and "f.jpg" in why and "n.jpg" not in why
    # a far shot no farther than the near one
    found, why = measure_heights(photo("n.jpg", focal_35mm=37), photo("f.jpg", focal_35mm=37),
                                 np.eye(3), (0, 0, 256))
    assert found is None and "not above" in why
    # a focal length that puts the near shot implausibly far (a cropped photo)
    found, why = measure_heights(photo("n.jpg", focal_35mm=900),
                                 photo("f.jpg", focal_35mm=900), H, (0, 0, 256))
    assert found is None and "outside" in why


def test_modes_declared_auto_measured():
    H, (f_near, f_far), side = camera_view(np.random.default_rng(0), 256, 2.414, 10.0, 2.5)
    near = photo("near.jpg", focal_35mm=f_near)
    far = photo("far.jpg", side, focal_35mm=f_far)
    bare = photo("near.jpg")
    declared = (4.0, 12.0)
    got = capture_heights("declared", near, far, H, (0, 0, 256), declared)
    assert (got.near, got.far) == declared and got.measured is None
    got = capture_heights("auto", near, far, H, (0, 0, 256), declared)
    assert got.far == pytest.approx(10.0, rel=0.015) and got.measured.far == got.far
    assert got.to_json()["measured"]["far"] == got.far and got.to_json()["declared"] == [4, 12]
    got = capture_heights("auto", bare, far, H, (0, 0, 256), declared)
    assert (got.near, got.far) == declared and "near.jpg" in got.source
    with pytest.raises(InputError, match=r"near\.jpg.*infer\.heights=auto"):
        capture_heights("measured", bare, far, H, (0, 0, 256), declared)
    with pytest.raises(ConfigError, match=r"infer\.heights"):
        capture_heights("exif", near, far, H, (0, 0, 256), declared)


def test_the_simulator_refuses_a_far_framing_that_does_not_fit():
    with pytest.raises(ValueError, match="zoom"):
        camera_view(np.random.default_rng(0), 256, 2.414, 10.0, 4.0)


def test_a_shot_far_from_the_models_height_is_warned_about():
    from nfp.capture.quality import QualityConfig, shot_heights

    q = QualityConfig()
    assert shot_heights(None, (2.414, 10.0), q).level == "ok"
    assert shot_heights((2.5, 9.0), (2.414, 10.0), q).level == "ok"
    low = shot_heights((2.5, 6.0), (2.414, 10.0), q)
    assert low.level == "warn" and "far shot" in low.message and "higher" in low.message
    assert low.value == pytest.approx(10 / 6)
    high = shot_heights((4.0, 10.5), (2.414, 10.0), q)
    assert high.level == "warn" and "near shot" in high.message and "lower" in high.message


def test_a_measurement_the_photos_centre_ratio_contradicts_is_not_used():
    # A far photo whose EXIF focal length leaves out a 2.5x zoom: its height comes out
    # 2.5x too low, (z_F / z_N)^2 6.25x below the pair's centre ratio, which the declared
    # heights match. A centre ratio that neither matches, or none, leaves the measurement
    # alone; so does one off the right heights by the 0.39x that the sideways offsets
    # give a glossy simulated pair.
    H, (f_near, f_far), side = camera_view(np.random.default_rng(0), 256, 2.414, 10.0, 2.5)
    near = photo("near.jpg", focal_35mm=f_near)
    far = photo("far.jpg", side, focal_35mm=f_far / 2.5)
    declared = (2.414, 10.0)
    kl = (10.0 / 2.414) ** 2 / 8  # the true heights, a far shot exposed 8x longer
    got = capture_heights("auto", near, far, H, (0, 0, 256), declared, kl, 1 / 8)
    assert got.measured is None and (got.near, got.far) == declared
    assert "K_L=2.15" in got.source and "zoom" in got.source
    with pytest.raises(InputError, match="K_L"):
        capture_heights("measured", near, far, H, (0, 0, 256), declared, kl, 1 / 8)
    for unreliable in (0.01, math.nan):
        got = capture_heights("auto", near, far, H, (0, 0, 256), declared, unreliable, 1 / 8)
        assert got.far == pytest.approx(4.0, rel=1e-6)
    # (declared heights that the 0.39x ratio fits within the tolerance: a margin of the
    # tolerance alone would discard the right measurement here)
    far = photo("far.jpg", side, focal_35mm=f_far)
    for ratio in (kl, 0.39 * kl):
        got = capture_heights("auto", near, far, H, (0, 0, 256), (2.414, 7.0), ratio, 1 / 8)
        assert got.far == pytest.approx(10.0, rel=1e-9)
