"""Registration of the far photo onto the near photo's pixel grid.

A ``registration`` plugin is a callable ``(near, far) -> Registration``: both photos are
float32 ``(H, W, 3)`` linear RGB in [0, 1], of any sizes and aspect ratios; the whole
near photo is the material area, the far photo (usually a zoomed shot) frames about the
same area with some table around it. The result's homography ``H`` maps FAR pixel
coordinates to NEAR pixel coordinates (OpenCV convention: x right, y down, pixel
centres at integer coordinates), so ``warp_to_near(far, H, near.shape)`` resamples the
far photo onto the near photo's pixels.

This module holds what the plugins share: the result and error types, grey-level
conversion, detection at a bounded size (:func:`downscale` and the scaling matrices that
bring a homography back to full resolution), robust fitting of matched points
(:func:`fit_matches`), sanity checks of a homography and warping. Synthetic pairs with a
known homography (tests, benchmarks) are in :mod:`nfp.testing.synthetic`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import cv2
import numpy as np

from nfp.errors import ConfigError, InputError, NfpError

Shape = tuple[int, ...]  # (h, w) or (h, w, c): only the first two entries are used

# Linear scale change between the photos beyond which a homography is implausible.
MAX_SCALE = 8.0
# Share of the near image's outline (mapped into the far photo) that must lie inside it.
MIN_OVERLAP = 0.5
# Corner spread (share of the near photo's long side) beyond which the matches do not pin
# a homography down. Simulated 256-px phone pairs of the held-out files: right homographies
# spread up to 0.021, the wrong ones SIFT returned 0.041 and more (benchmarks/README.md,
# "Flash-lit phone pairs"; its flash setup refuses 3 right ones of 76 for it).
MAX_CORNER_SPREAD = 0.03
SPREAD_HINT = (" (a repetitive or faint texture matched in one small area: photograph the "
               "sample with the markers, registration=markers, or in a frame, "
               "registration=corner_box)")
# The robust estimator's consensus is degenerate: the matches that agree do so by chance
# (on simulated flash pairs of glossy marble and metal mixes, under 10 % of the matches
# are right, and the true homography has fewer inliers than the degenerate one).
CHANCE_HINT = (" (the matches that agree do so by chance, as on a glossy, faint or "
               "repetitive sample: photograph it with the markers, registration=markers, or "
               "in a frame, registration=corner_box)")
# Seeded tries of the robust estimator in fit_matches (the one with most inliers is kept).
ESTIMATOR_SEEDS = 3
# subset_fits: how many refits, each to what share of the inliers.
SUBSET_DRAWS, SUBSET_SHARE = 40, 0.6
# The prior's standard deviation of a homography's perspective terms (perspective_prior):
# a phone's main camera (half field of view 35 deg) turned 2 deg about each axis from
# looking straight down puts about 0.024 into them; benchmarks/README.md ("Perspective
# prior") has the choice.
PERSPECTIVE_STD = 0.02
# An ECC fit ending below this correlation is not a measurement of the pair's offset.
_ECC_MIN_RHO = 0.25
_REC709 = np.array([0.2126, 0.7152, 0.0722], np.float32)
_RESERVED = ("H", "method", "inliers", "rmse_px")


# ---- result, error, protocol ------------------------------------------------------
@dataclass
class Registration:
    """A far -> near homography and how well it fits.

    Attributes:
        H: ``(3, 3)`` float64, maps far pixel coordinates to near pixel coordinates.
        method: the plugin that produced it (for ``auto``: the one that succeeded).
        inliers: correspondences consistent with ``H``.
        rmse_px: reprojection RMSE of the inliers, in near pixels.
        details: JSON-serialisable extras (match counts, timings, what ``auto`` tried).
    """

    H: np.ndarray
    method: str
    inliers: int
    rmse_px: float
    details: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.H = np.asarray(self.H, np.float64).reshape(3, 3)
        clash = [k for k in _RESERVED if k in self.details]
        if clash:
            raise ValueError(f"Registration.details may not use the keys {clash}")

    def to_json(self) -> dict[str, Any]:
        """``{"H": 3x3 nested list, "method", "inliers", "rmse_px", **details}``."""
        return {"H": self.H.tolist(), "method": self.method, "inliers": int(self.inliers),
                "rmse_px": float(self.rmse_px), **self.details}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Registration:
        """The inverse of :meth:`to_json`."""
        rest = {k: v for k, v in data.items() if k not in _RESERVED}
        return cls(np.array(data["H"], np.float64), str(data["method"]), int(data["inliers"]),
                   float(data["rmse_px"]), rest)


class RegistrationError(NfpError):
    """A photo pair a method cannot register; the message says why.

    Attributes:
        method: the plugin that failed.
        reason: why, as one phrase (the message is ``"<method>: <reason>"``).
    """

    def __init__(self, method: str, reason: str) -> None:
        self.method, self.reason = method, reason
        super().__init__(f"{method}: {reason}")


class Registrar(Protocol):
    """What a ``registration`` plugin is: ``(near, far) -> Registration``."""

    def __call__(self, near: np.ndarray, far: np.ndarray) -> Registration: ...


# ---- images and coordinates -------------------------------------------------------
def luminance(img: np.ndarray) -> np.ndarray:
    """Linear Rec. 709 luminance ``(H, W)`` float32 in [0, 1] of a linear ``(H, W, 3)`` image.

    Raises:
        InputError: not an ``(H, W, 3)`` array.
    """
    img = np.asarray(img)
    if img.ndim != 3 or img.shape[2] != 3 or min(img.shape[:2]) < 2:
        raise InputError(None, f"expected a linear (H, W, 3) RGB image, got shape {img.shape}")
    return np.clip(np.clip(img.astype(np.float32, copy=False), 0.0, 1.0) @ _REC709, 0.0, 1.0)


def to_gray8(img: np.ndarray) -> np.ndarray:
    """Gamma-2.2 encoded luminance of a linear ``(H, W, 3)`` image, ``(H, W)`` uint8.

    Detectors are tuned on display-referred images, whose steps are perceptually even.
    """
    return np.round(255.0 * luminance(img) ** (1 / 2.2)).astype(np.uint8)


def shading_free(img: np.ndarray, share: float = 1 / 16, min_sigma: float = 4.0) -> np.ndarray:
    """Log luminance minus its local mean, ``(H, W)`` float32, of a linear ``(H, W, 3)``
    image: exposure is a constant there and the flash falloff a smooth term, both
    removed, while the sample's structure stays. The local mean is a Gaussian of sigma
    ``share`` x the long side (at least ``min_sigma`` px), taken at up to 256 px and
    upsampled, so large photos cost no more than small ones."""
    g = np.log(luminance(img) + 1e-3)
    small, _ = downscale(g, 256)
    sigma = max(min_sigma * max(small.shape) / max(g.shape), share * max(small.shape))
    mean = cv2.resize(cv2.GaussianBlur(small, (0, 0), sigma), (g.shape[1], g.shape[0]),
                      interpolation=cv2.INTER_LINEAR)
    return g - mean


def flat_gray8(img: np.ndarray) -> np.ndarray:
    """:func:`shading_free` stretched to ``(H, W)`` uint8 (0.5 and 99.5 percentiles at 0
    and 255): a detector's input where the near flash lights one part of the sample far
    more brightly than the rest."""
    x = shading_free(img)
    step = max(1, round(math.sqrt(x.size / 1e6)))  # the percentiles from about 1 Mpx
    lo, hi = np.percentile(x[::step, ::step], [0.5, 99.5])
    return np.round(255.0 * np.clip((x - lo) / max(hi - lo, 1e-6), 0.0, 1.0)).astype(np.uint8)


def apply_homography(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """``(N, 2)`` points mapped by ``H`` (with the perspective division)."""
    pts = np.asarray(pts, np.float64).reshape(-1, 2)
    return cv2.perspectiveTransform(pts[None], np.asarray(H, np.float64))[0]


def scale_matrix(from_shape: Shape, to_shape: Shape) -> np.ndarray:
    """The ``(3, 3)`` map from pixel coordinates of an image to those of its resize.

    ``cv2.resize`` aligns pixel edges, not centres: ``x' = (x + 0.5) * s - 0.5``.
    """
    sx, sy = to_shape[1] / from_shape[1], to_shape[0] / from_shape[0]
    return np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])


def downscale(img: np.ndarray, max_side: int | None) -> tuple[np.ndarray, np.ndarray]:
    """``img`` resized (area average) so that its long side is at most ``max_side``.

    Returns:
        the resized image and the ``(3, 3)`` matrix mapping full-resolution pixel
        coordinates to its pixel coordinates (identity when no resize was needed).
    """
    h, w = img.shape[:2]
    if max_side is None or max(h, w) <= max_side:
        return img, np.eye(3)
    f = max_side / max(h, w)
    size = (max(1, round(w * f)), max(1, round(h * f)))
    small = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    return small, scale_matrix(img.shape, small.shape)


def outline(shape: Shape) -> np.ndarray:
    """The corners TL, TR, BR, BL of an image's area, ``(4, 2)``: (-0.5, -0.5) to
    (w - 0.5, h - 0.5), the outer edges of its corner pixels."""
    h, w = shape[:2]
    return np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])


def warp_to_near(far: np.ndarray, H: np.ndarray, near_shape: Shape
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The far photo resampled onto the near photo's pixels (bilinear).

    Args:
        far: ``(h, w, C)`` image.
        H: far -> near homography.
        near_shape: ``(H, W)`` (or ``(H, W, C)``) of the near photo.

    Returns:
        the warped image ``(H, W, C)`` float32 (0 where the far photo has no data) and
        the ``(H, W)`` bool mask of pixels whose source lies inside the far photo.
    """
    h, w = near_shape[:2]
    fh, fw = far.shape[:2]
    H = np.asarray(H, np.float64)
    warped = cv2.warpPerspective(np.asarray(far, np.float32), H, (w, h),
                                 flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    # The source of each near pixel, tested directly (warping a mask of ones would blur
    # the border and depend on the interpolation).
    inv = np.linalg.inv(H)
    xs, ys = np.arange(w, dtype=np.float64)[None], np.arange(h, dtype=np.float64)[:, None]
    sw = inv[2, 0] * xs + inv[2, 1] * ys + inv[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        sx = (inv[0, 0] * xs + inv[0, 1] * ys + inv[0, 2]) / sw
        sy = (inv[1, 0] * xs + inv[1, 1] * ys + inv[1, 2]) / sw
    valid = (sw > 0) & (sx >= 0) & (sx <= fw - 1) & (sy >= 0) & (sy <= fh - 1)
    return warped, valid


def reprojection_rmse(src_pts: np.ndarray, dst_pts: np.ndarray, H: np.ndarray) -> float:
    """RMSE (px, in ``dst``'s frame) of ``H`` mapping ``src_pts`` ``(N, 2)`` onto ``dst_pts``."""
    dst = np.asarray(dst_pts, np.float64).reshape(-1, 2)
    if len(dst) == 0:
        return float("nan")
    d = apply_homography(H, src_pts) - dst
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


def corner_error(H_est: np.ndarray, H_true: np.ndarray, near_shape: Shape) -> float:
    """Mean distance (near px) between where two far -> near homographies put the far
    points that belong at the near photo's 4 corners: how far off the estimate warps the
    far photo's content at the corners of the near one.

    (Mapping the corners of a ``near_shape`` image as far points, as this did until
    session 41, measures the error where the far photo's corners go, outside the near
    photo when the far shot frames more than the sample.)"""
    corners = outline(near_shape)
    d = apply_homography(H_est @ np.linalg.inv(H_true), corners) - corners
    return float(np.mean(np.linalg.norm(d, axis=1)))


def signed_area(quad: np.ndarray) -> float:
    x, y = quad[:, 0], quad[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def check_homography(H: np.ndarray, near_shape: Shape, far_shape: Shape,
                     method: str = "registration") -> np.ndarray:
    """``H`` normalised (``H[2, 2] = 1``), or a :class:`RegistrationError` saying why it is
    degenerate.

    The near image's outline is mapped into the far photo; it must be finite, in front
    of the camera (no corner at or past the horizon), a convex quadrilateral of the same
    orientation (no mirror flip), between ``1 / MAX_SCALE`` and ``MAX_SCALE`` times the
    near image's size, and lie at least ``MIN_OVERLAP`` inside the far photo.
    """
    H = np.asarray(H, np.float64)

    def fail(why: str) -> RegistrationError:
        return RegistrationError(method, f"degenerate homography: {why}")

    if H.shape != (3, 3) or not np.isfinite(H).all():
        raise fail("not a finite 3x3 matrix")
    # Conditioning in coordinates normalised to [-1, 1], where a good H is close to a
    # similarity: pixel units would make every homography look ill-conditioned.
    norm_n, norm_f = (scale_matrix(s, (2, 2)) for s in (near_shape, far_shape))
    if np.linalg.cond(norm_n @ H @ np.linalg.inv(norm_f)) > 1e8:
        raise fail("the matrix is (nearly) singular")
    H = H / H[2, 2] if abs(H[2, 2]) > 1e-12 else H
    inv = np.linalg.inv(H)
    corners = outline(near_shape)
    w = np.c_[corners, np.ones(4)] @ inv[2]
    if not (np.all(w > 0) or np.all(w < 0)):
        raise fail("the near image's corners map across the horizon of the far photo")
    quad = apply_homography(inv, corners)
    area, near_area = signed_area(quad), signed_area(corners)
    if area <= 0:
        raise fail("it mirrors the image (orientation flip)")
    if not cv2.isContourConvex(quad.astype(np.float32).reshape(-1, 1, 2)):
        raise fail("the near image's corners map to a non-convex quadrilateral")
    scale = math.sqrt(area / near_area)
    if not 1 / MAX_SCALE <= scale <= MAX_SCALE:
        raise fail(f"scale change {scale:.3g}x between the photos (allowed: "
                   f"1/{MAX_SCALE:g} to {MAX_SCALE:g})")
    inside, _ = cv2.intersectConvexConvex(quad.astype(np.float32),
                                          outline(far_shape).astype(np.float32))
    if inside < MIN_OVERLAP * area:
        raise fail(f"only {inside / area:.0%} of the near image maps inside the far photo")
    return H


# ---- fitting matched points -------------------------------------------------------
Refiner = Callable[[np.ndarray], tuple[np.ndarray | None, str]]


def subset_fits(far_pts: np.ndarray, near_pts: np.ndarray, seed: int = 0) -> list[np.ndarray]:
    """Plain least-squares far -> near homographies ``(3, 3)`` fitted to ``SUBSET_DRAWS``
    random subsets of ``SUBSET_SHARE`` of the correspondences ``(N, 2)`` (at least 4 each;
    seeded, so repeatable; a degenerate subset gives none). Their scatter is how well the
    matches pin the homography down, whatever their errors' distribution: keypoints on
    relief lit from different sides err together, not independently."""
    rng = np.random.default_rng(seed)
    n = len(far_pts)
    k = min(n, max(4, round(SUBSET_SHARE * n)))
    fits = []
    for _ in range(SUBSET_DRAWS):
        idx = rng.choice(n, size=k, replace=False)
        Hb = cv2.findHomography(far_pts[idx], near_pts[idx], 0)[0]
        if Hb is not None:
            fits.append(Hb)
    return fits


def corner_spread(H: np.ndarray, fits: list[np.ndarray], near_shape: Shape) -> float:
    """How far the near photo's corners move between the homographies of
    :func:`subset_fits`: the largest per-corner RMS distance (near px) from where ``H``,
    the fit to all the inliers, puts them.

    Inliers spread over the sample pin a homography down (under a pixel on a 256-px
    photo); a handful, or many in one small area, leave its perspective free, and then
    ``H`` can be off by tens of pixels at the corners while fitting them perfectly (seen
    on repetitive and faint textures).

    Returns:
        the spread in near pixels; ``inf`` when under half the subsets gave a homography.
    """
    if len(fits) < SUBSET_DRAWS // 2:
        return math.inf
    corners = outline(near_shape)
    back = np.linalg.inv(H)  # near -> far, so each refit maps the corners near -> near
    moved = np.stack([apply_homography(Hb @ back, corners) - corners for Hb in fits])
    return float(np.sqrt((moved ** 2).sum(-1).mean(0)).max())  # per corner, then the worst


def unit_frame(near_shape: Shape) -> np.ndarray:
    """``(3, 3)``: near pixels to coordinates centred on the photo and divided by half its
    long side (where :func:`perspective_prior` states the perspective terms)."""
    s = max(near_shape[:2]) / 2
    cx, cy = (near_shape[1] - 1) / 2, (near_shape[0] - 1) / 2
    return np.array([[1 / s, 0, -cx / s], [0, 1 / s, -cy / s], [0, 0, 1]])


def perspective_prior(H: np.ndarray, fits: list[np.ndarray], near_shape: Shape,
                      std: float) -> np.ndarray:
    """The far -> near homography ``H`` (fitted to all the inliers) updated by a Gaussian
    prior on its perspective: the near -> far map's perspective terms (its last row, for
    near coordinates centred and divided by half the near photo's long side) drawn from
    N(0, ``std``^2).

    A phone held over a flat sample is tilted a few degrees, and that is all the
    perspective a pair has (a turn by t of a camera whose half field of view is a puts
    about ``tan t * tan a`` into these terms). Inliers in part of the sample leave the
    perspective nearly free, and a least-squares fit then extrapolates one that puts the
    far corners tens of pixels off; inliers over the sample pin it down, and the prior
    hardly moves it. How free it is comes from the scatter of the subset fits (m =
    ``SUBSET_SHARE`` of the n inliers each): their covariance about ``H`` is ``n / m - 1``
    times that of ``H`` itself. The update is the conditional (Kalman) one: the perspective terms
    shrink by their uncertainty against the prior's, and the other six entries move with
    them as the subsets say they covary.

    Args:
        H: ``(3, 3)`` far -> near homography.
        fits: :func:`subset_fits` of the same inliers.
        std: the prior's standard deviation of each perspective term (> 0; see
            :func:`check_perspective_std`).

    Returns:
        ``(3, 3)`` the updated homography (``H`` when there are under 8 fits).
    """
    if len(fits) < 8:
        return H
    Tn = unit_frame(near_shape)

    def params(Hx: np.ndarray) -> np.ndarray:  # near -> far, near coordinates normalised
        G = np.linalg.inv(Hx) @ np.linalg.inv(Tn)
        return (G / G[2, 2]).ravel()[:8]

    theta = params(H)
    dev = np.stack([params(Hb) for Hb in fits]) - theta
    cov = dev.T @ dev / len(fits) / (1 / SUBSET_SHARE - 1)  # of H's parameters
    gain = cov[:, 6:] @ np.linalg.inv(cov[6:, 6:] + std ** 2 * np.eye(2))  # (8, 2)
    out = np.linalg.inv(np.append(theta - gain @ theta[6:], 1.0).reshape(3, 3) @ Tn)
    return out / out[2, 2]


def check_perspective_std(method: str, std: float | None) -> float | None:
    """A plugin's ``perspective_std``: ``None`` or a positive number (0 would force an
    affine map, singular when the matches say nothing of the perspective)."""
    if std is not None and not (isinstance(std, int | float) and std > 0):
        raise ConfigError(f"registration={method}: perspective_std must be a positive "
                          f"number or null, got {std!r}")
    return None if std is None else float(std)


def fit_matches(method: str, far_pts: np.ndarray, near_pts: np.ndarray, *,
                far_scale: np.ndarray, near_scale: np.ndarray, near_shape: Shape,
                far_shape: Shape, threshold_px: float, min_inliers: int,
                max_spread: float | None = MAX_CORNER_SPREAD,
                perspective_std: float | None = PERSPECTIVE_STD,
                estimator: int = cv2.USAC_MAGSAC, refine: Refiner | None = None,
                details: dict[str, Any] | None = None) -> Registration:
    """A checked full-resolution homography from matches found at detection size.

    Args:
        method: the plugin's name, for messages.
        far_pts, near_pts: ``(N, 2)`` matched points, in the pixel frames of the images
            the detector saw; ``far_scale`` / ``near_scale`` map full-resolution pixel
            coordinates to those frames (:func:`downscale`).
        threshold_px: inlier threshold, in detection pixels of the near image.
        min_inliers: fewer inliers are an error.
        max_spread: the largest :func:`corner_spread` accepted, as a share of the near
            photo's long side; more is an error (the matches do not pin the homography
            down); ``None``: not checked.
        perspective_std: the prior's standard deviation of the perspective terms
            (:func:`perspective_prior`, applied once the spread has passed);
            ``None``: a plain least-squares fit.
        estimator: ``cv2.USAC_MAGSAC``, ``cv2.RANSAC``, ...
        refine: an optional final polish of the full-resolution H (:func:`refine_ecc`),
            returning the new H or ``None``, and a note.
        details: extras recorded in the result.

    The robust estimate is polished by a least-squares (Levenberg-Marquardt) fit over its
    inliers and brought back to full resolution, ``H = near_scale^-1 @ H_det @ far_scale``.
    Inliers that leave the corners free (:func:`corner_spread` over ``max_spread``) are
    an error rather than a guess; those that pass are refitted under the perspective
    prior (``perspective_std``). A ``refine`` result is kept only when it passes
    :func:`check_homography` and keeps the inliers' RMSE within ``1.25 * rmse + 0.25`` px
    (it may not contradict them).
    """
    far_pts = np.asarray(far_pts, np.float64).reshape(-1, 2)
    near_pts = np.asarray(near_pts, np.float64).reshape(-1, 2)
    n, need = len(far_pts), max(4, min_inliers)
    if n < need:
        raise RegistrationError(method, f"only {n} correspondences (need >= {need})")
    # The robust estimator draws its samples from OpenCV's global RNG: seeded, the result
    # is a function of the matches alone (not of what ran before in the process). Its
    # consensus can differ from seed to seed on few or biased matches (seen: 2.3 and 92 px
    # off at the corners, 35 and 30 inliers): the largest of ESTIMATOR_SEEDS tries is kept.
    fits = []
    for seed in range(ESTIMATOR_SEEDS):
        cv2.setRNGSeed(seed)
        H, mask = cv2.findHomography(far_pts, near_pts, estimator, threshold_px,
                                     maxIters=10_000, confidence=0.9999)
        if H is not None:
            fits.append((int(mask.sum()), -seed, H, mask))
    if not fits:
        raise RegistrationError(method, f"no homography fits the {n} correspondences")
    _, _, H, mask = max(fits, key=lambda f: f[:2])
    inl = mask.ravel().astype(bool)
    if inl.sum() < need:
        raise RegistrationError(method, f"only {int(inl.sum())} of {n} correspondences agree on "
                                f"a homography (need >= {need})")
    # cv2's plain fit returns None for (nearly) degenerate point sets: keep the robust H.
    refined = cv2.findHomography(far_pts[inl], near_pts[inl], 0)[0] if inl.sum() > 4 else None
    H = H if refined is None else refined
    try:
        H = check_homography(np.linalg.inv(near_scale) @ H @ far_scale, near_shape, far_shape,
                             method)
    except RegistrationError as e:
        raise RegistrationError(method, f"the {int(inl.sum())} of {n} matches that agree "
                                f"give a {e.reason}{CHANCE_HINT}") from None
    far_full = apply_homography(np.linalg.inv(far_scale), far_pts[inl])
    near_full = apply_homography(np.linalg.inv(near_scale), near_pts[inl])
    fits = subset_fits(far_full, near_full)
    spread = corner_spread(H, fits, near_shape)
    side = max(near_shape[:2])
    if max_spread is not None and not spread <= max_spread * side:
        moved = (f"{spread / side:.1%} of the near photo" if spread < side
                 else "more than the near photo's side")
        raise RegistrationError(method, (
            f"the {int(inl.sum())} matches that agree do not pin the homography down: the "
            f"corners move by up to {spread:.0f} px ({moved}, at most {max_spread:.1%} "
            f"accepted) between fits to subsets of them{SPREAD_HINT}"))
    extra: dict[str, Any] = {"correspondences": n,
                             "corner_spread_px": round(spread, 3) if math.isfinite(spread)
                             else None}
    if perspective_std is not None:  # after the check: no pair the matches leave free gets in
        fitted, H = H, check_homography(perspective_prior(H, fits, near_shape, perspective_std),
                                        near_shape, far_shape, method)
        extra["perspective_prior_moved_px"] = round(corner_error(H, fitted, near_shape), 3)
    rmse = reprojection_rmse(far_full, near_full, H)
    if refine is not None:
        polished, note = refine(H)
        if polished is not None:
            try:
                polished = check_homography(polished, near_shape, far_shape, method)
            except RegistrationError as e:
                polished, note = None, f"rejected: {e.reason}"
        if polished is not None:
            new_rmse = reprojection_rmse(far_full, near_full, polished)
            if new_rmse <= 1.25 * rmse + 0.25:
                H, rmse = polished, new_rmse
            else:
                note = (f"rejected: it moves the inliers to {new_rmse:.2f} px RMSE "
                        f"(from {rmse:.2f})")
        extra["refine"] = note
    return Registration(H, method, int(inl.sum()), rmse, {**extra, **(details or {})})


def _band(gray: np.ndarray, sigma: float) -> np.ndarray:
    """Grey levels minus their local mean: drops shading (flash falloff, exposure)."""
    g = gray.astype(np.float32)
    return g - cv2.GaussianBlur(g, (0, 0), sigma)


def refine_ecc(near_gray: np.ndarray, far_gray: np.ndarray, H: np.ndarray, side: int = 512,
               iterations: int = 50) -> tuple[np.ndarray | None, str]:
    """Polish a far -> near homography by ECC (``cv2.findTransformECC``) on band-passed
    grey images, coarse to fine at ``side / 2`` and ``side`` px (near long side).

    Args:
        near_gray, far_gray: full-resolution ``(H, W)`` grey images (:func:`to_gray8`).
        H: the far -> near homography to polish.

    Returns:
        the polished H, or ``None`` when ECC fails or lowers the correlation; and a note.
    """
    rho0 = rho = float("nan")
    for level in (side // 2, side):
        gn, sn = downscale(near_gray, level)
        hl = sn @ H
        # Pre-shrink the far photo to about this level's resolution: warping alone
        # would alias when it is much larger.
        quad = apply_homography(np.linalg.inv(hl), outline(gn.shape))
        shrink = math.sqrt(signed_area(outline(gn.shape)) / max(signed_area(quad), 1e-9))
        gf, sf = downscale(far_gray, math.ceil(max(far_gray.shape) * shrink))
        hl = hl @ np.linalg.inv(sf)
        size = (gn.shape[1], gn.shape[0])
        warped = cv2.warpPerspective(gf.astype(np.float32), hl, size, flags=cv2.INTER_LINEAR)
        sigma = level / 128
        valid = cv2.warpPerspective(np.ones_like(gf), hl, size, flags=cv2.INTER_NEAREST)
        r = math.ceil(3 * sigma)
        mask = cv2.erode(valid, np.ones((2 * r + 1, 2 * r + 1), np.uint8))
        near_b, far_b = _band(gn, sigma), _band(warped, sigma)
        start = cv2.computeECC(near_b, far_b, mask)
        rho0 = start if np.isnan(rho0) else rho0
        criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, iterations, 1e-6)
        try:
            rho, W = cv2.findTransformECC(near_b, far_b, np.eye(3, dtype=np.float32),
                                          cv2.MOTION_HOMOGRAPHY, criteria, mask, 3)
        except cv2.error:
            return None, f"ecc did not converge at {level} px"
        if rho < start:
            return None, f"ecc lowered the correlation at {level} px ({start:.3f} -> {rho:.3f})"
        H = np.linalg.inv(sn) @ np.linalg.inv(W.astype(np.float64)) @ hl @ sf
    return H / H[2, 2], f"ecc at {side} px: correlation {rho0:.3f} -> {rho:.3f}"


# ---- pre-aligned pairs ------------------------------------------------------------
@dataclass
class Agreement:
    """How well a same-size pair agrees pixel for pixel (:func:`identity_agreement`).

    Attributes:
        correlation: normalised correlation of the two photos' gradient images, as given.
        offset_px: the residual shift (px, full resolution) at which that correlation
            peaks, from parabolas through the one-pixel shifts; ``inf`` when the peak is
            not at the identity.
        drift_px: how far (px, full resolution, the worst corner) a rigid ECC fit
            started at the identity moves; ``None`` when ECC fails or ends on a weak
            fit (too little structure), and then only the correlation speaks.
    """

    correlation: float
    offset_px: float
    drift_px: float | None

    def agrees(self, min_correlation: float, max_offset_px: float) -> bool:
        """The pair is registered as given: the correlation is high enough, it peaks at
        the identity and neither measure moves more than ``max_offset_px``."""
        return (self.correlation >= min_correlation and self.offset_px <= max_offset_px
                and (self.drift_px is None or self.drift_px <= max_offset_px))

    def to_json(self) -> dict[str, float | None]:
        return {"correlation": round(self.correlation, 4),
                "offset_px": self.offset_px if math.isfinite(self.offset_px) else None,
                "drift_px": self.drift_px}


def identity_agreement(near: np.ndarray, far: np.ndarray, max_side: int = 1024) -> Agreement:
    """Whether a same-size pair ``(H, W, 3)`` is already registered.

    Each photo's log luminance (brightness and exposure become additive), minus its
    local mean (the flash fall-off), is compared at detection size (long side <=
    ``max_side``) in two ways: the correlation of the two gradient fields at the
    identity and at the eight one-pixel shifts (a shifted pair peaks elsewhere, a
    rotated one correlates weakly), and a rigid ECC fit from the identity (which finds a
    shift or rotation of a pixel or more where the photos have enough structure).
    Structure, not lighting, is compared: the two shots' light differs.
    """
    a, b = (shading_free(downscale(img, max_side)[0]) for img in (near, far))
    scale = max(near.shape[:2]) / max(a.shape)
    ga, gb = (np.stack([cv2.Sobel(x, cv2.CV_32F, 1, 0), cv2.Sobel(x, cv2.CV_32F, 0, 1)])
              for x in (a, b))
    m = 4  # border left out, so every shifted window stays inside
    core = ga[:, m:-m, m:-m]

    def corr(dy: int, dx: int) -> float:
        other = gb[:, m + dy:gb.shape[1] - m + dy, m + dx:gb.shape[2] - m + dx]
        den = math.sqrt(float((core**2).sum()) * float((other**2).sum()))
        return float((core * other).sum()) / max(den, 1e-12)
    c = np.array([[corr(dy, dx) for dx in (-1, 0, 1)] for dy in (-1, 0, 1)])

    def vertex(lo: float, mid: float, hi: float) -> float:  # parabola peak offset
        curv = lo - 2 * mid + hi
        return 0.5 * (lo - hi) / curv if curv < 0 else 0.0
    offset = (float("inf") if c[1, 1] < c.max() else
              round(math.hypot(vertex(*c[1]), vertex(*c[:, 1])) * scale, 3))
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-6)
    try:
        rho, warp = cv2.findTransformECC(a, b, np.eye(2, 3, dtype=np.float32),
                                         cv2.MOTION_EUCLIDEAN, criteria, None, 3)
    except cv2.error:
        rho = 0.0
    drift = None  # ECC that fails or ends on a weak fit (seen: 17 px at 0.10) has no say
    if rho >= _ECC_MIN_RHO:
        corners = outline(a.shape)
        moved = apply_homography(np.r_[warp, [[0, 0, 1]]], corners) - corners
        drift = round(float(np.linalg.norm(moved, axis=1).max()) * scale, 3)
    return Agreement(float(c[1, 1]), offset, drift)


def identity_registration(near: np.ndarray, far: np.ndarray, method: str,
                          details: dict[str, Any] | None = None) -> Registration:
    """The identity as a :class:`Registration` of a same-size pair (every pixel is a
    correspondence), or a :class:`RegistrationError` when the sizes differ."""
    if near.shape[:2] != far.shape[:2]:
        (nh, nw), (fh, fw) = near.shape[:2], far.shape[:2]
        raise RegistrationError(method, f"the photos differ in size (near {nw}x{nh}, far "
                                f"{fw}x{fh}): a pre-aligned pair has one pixel grid; use a "
                                "registration method (registration=sift or auto)")
    h, w = near.shape[:2]
    return Registration(np.eye(3), method, h * w, 0.0, details or {})
