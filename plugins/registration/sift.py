"""SIFT features, Lowe's ratio test and a MAGSAC++ homography (the default, offline).

Detection runs at a bounded size (``max_side``); the homography is fitted in those
frames, polished by least squares over the inliers and brought back to full resolution
(:func:`nfp.capture.registration.fit_matches`), which refuses one its inliers do not pin
down (``max_corner_spread``). A final ECC pass on band-passed images
(:func:`nfp.capture.registration.refine_ecc`) cuts the corner error several-fold (see
``benchmarks/README.md``); it is kept only when it raises the correlation and agrees
with the inliers. When the plain grey images do not register, shading-free ones are
tried (``images``): the near flash lights the sample's centre far brighter than the rest.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial
from typing import Any

import cv2
import numpy as np

from nfp.capture.registration import (
    CHANCE_HINT,
    MAX_CORNER_SPREAD,
    PERSPECTIVE_STD,
    SPREAD_HINT,
    Registration,
    RegistrationError,
    check_perspective_std,
    downscale,
    fit_matches,
    flat_gray8,
    refine_ecc,
    to_gray8,
)
from nfp.errors import ConfigError
from nfp.registry import register

# The grey images a try detects on, by name (`images`).
_GREYS = {"plain": to_gray8, "flat": flat_gray8}
_EXACT_MATCHES = 4_000_000  # descriptor pairs up to which brute-force matching is used
PLAIN_KEYPOINTS = 50  # fewer in either photo: a sample with too little texture to match
PLAIN_HINT = (" (a plain sample has too little texture to match: photograph it with the "
              "markers, registration=markers, or in a frame, registration=corner_box; "
              "registration=auto tries both after sift)")


@register("registration", "sift")
class SiftRegistration:
    """Args:
        max_side: long side (px) of the images the detector sees; ``None``: full size.
        ratio: Lowe's ratio test threshold (best / second-best descriptor distance).
        min_inliers: fewer inliers than this is a failure.
        threshold_px: MAGSAC++ inlier threshold, in near pixels at detection size.
        max_features: keypoints kept per image (strongest first), 0 for all.
        contrast_thresholds: SIFT contrast thresholds tried in turn while the matches are
            few (under ``4 * min_inliers``): low-contrast samples need a lower one, which
            elsewhere only adds weak keypoints and time.
        refine_side: near long side (px) of the final ECC polish; ``None``: no polish.
        images: the grey images tried in turn until one registers: ``plain`` (the
            gamma-encoded luminance), ``flat`` (its log without the shading,
            :func:`nfp.capture.registration.flat_gray8`: where the near flash lights
            part of the sample far more brightly than the rest).
        max_corner_spread: how far (share of the near photo's long side) the corners may
            move between fits to subsets of the inliers; ``None``: not checked.
        perspective_std: the prior's standard deviation of the homography's perspective
            terms (a hand-held phone's tilt:
            :func:`nfp.capture.registration.perspective_prior`); ``None``: none.
    """

    def __init__(self, max_side: int | None = 1600, ratio: float = 0.75, min_inliers: int = 12,
                 threshold_px: float = 2.0, max_features: int = 20000,
                 contrast_thresholds: Sequence[float] = (0.04, 0.01),
                 refine_side: int | None = 512, images: Sequence[str] = ("plain", "flat"),
                 max_corner_spread: float | None = MAX_CORNER_SPREAD,
                 perspective_std: float | None = PERSPECTIVE_STD) -> None:
        if not 0 < ratio < 1:
            raise ConfigError(f"registration=sift: ratio must be in (0, 1), got {ratio}")
        if not contrast_thresholds:
            raise ConfigError("registration=sift: contrast_thresholds is empty")
        images = [images] if isinstance(images, str) else list(images)
        if not images or any(i not in _GREYS for i in images):
            raise ConfigError(f"registration=sift: images must be a non-empty list of "
                              f"{', '.join(_GREYS)}; got {list(images)}")
        self.max_side, self.ratio, self.min_inliers = max_side, ratio, min_inliers
        self.threshold_px, self.max_features = threshold_px, max_features
        self.contrast_thresholds = [float(c) for c in contrast_thresholds]
        self.refine_side, self.max_corner_spread = refine_side, max_corner_spread
        self.perspective_std = check_perspective_std("sift", perspective_std)
        self.images = [str(i) for i in images]

    def _match(self, smalls: list[np.ndarray], contrast: float
               ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
        """Ratio-test matches, far and near points ``(N, 2)`` at detection size."""
        sift = cv2.SIFT_create(nfeatures=self.max_features, contrastThreshold=contrast)
        (kn, dn), (kf, df) = (sift.detectAndCompute(g, None) for g in smalls)
        good = []
        if len(kn) >= 2 and len(kf) >= 2:
            # Exact matching of 20k x 20k descriptors would dominate the run time:
            # approximate nearest neighbours (FLANN k-d trees) then, exact when cheap.
            matcher = (cv2.BFMatcher() if len(kn) * len(kf) <= _EXACT_MATCHES else
                       cv2.FlannBasedMatcher({"algorithm": 1, "trees": 4}, {"checks": 64}))
            cv2.setRNGSeed(0)  # FLANN's randomised trees: the same matches on every run
            pairs = [p for p in matcher.knnMatch(df, dn, k=2) if len(p) == 2]
            good = [m for m, n in pairs if m.distance < self.ratio * n.distance]
        far_pts = np.float64([kf[m.queryIdx].pt for m in good]).reshape(-1, 2)
        near_pts = np.float64([kn[m.trainIdx].pt for m in good]).reshape(-1, 2)
        return far_pts, near_pts, {"keypoints": [len(kn), len(kf)], "matches": len(good),
                                   "contrast_threshold": contrast}

    def __call__(self, near: np.ndarray, far: np.ndarray) -> Registration:
        failures = []
        for kind in self.images:
            try:
                reg = self._register([_GREYS[kind](img) for img in (near, far)], near.shape,
                                     far.shape)
            except RegistrationError as e:
                failures.append(e.reason if not failures else f"on {kind} images: {e.reason}")
                continue
            reg.details["images"] = kind
            if failures:  # why the earlier kinds did not register
                reg.details["images_failed"] = failures
            return reg
        # the tries' advice, said once at the end
        hints = [h for h in (PLAIN_HINT, SPREAD_HINT, CHANCE_HINT)
                 if any(h in f for f in failures)]
        for hint in hints:
            failures = [f.replace(hint, "") for f in failures]
        raise RegistrationError("sift", "; ".join(failures) + "".join(hints[:1]))

    def _register(self, grays: list[np.ndarray], near_shape: tuple[int, ...],
                  far_shape: tuple[int, ...]) -> Registration:
        """One try on grey images ``(H, W)`` uint8, near and far."""
        (small_n, sn), (small_f, sf) = (downscale(g, self.max_side) for g in grays)
        need = max(4, self.min_inliers)
        best: tuple[np.ndarray, np.ndarray, dict[str, Any]] | None = None
        for contrast in self.contrast_thresholds:
            found = self._match([small_n, small_f], contrast)
            if best is None or found[2]["matches"] > best[2]["matches"]:
                best = found
            if best[2]["matches"] >= 4 * need:
                break
        far_pts, near_pts, info = best
        kn, kf = info["keypoints"]
        # a plain sample (one paint, one sheet of metal) has next to nothing to match
        plain = PLAIN_HINT if min(kn, kf) < PLAIN_KEYPOINTS else ""
        if min(kn, kf) < 2:
            raise RegistrationError("sift", f"too few keypoints (near {kn}, far {kf}): "
                                    f"blank, blurred or badly exposed photo?{plain}")
        if info["matches"] < need:
            raise RegistrationError("sift", f"only {info['matches']} matches after the ratio "
                                    f"test (need >= {need}; keypoints: near {kn}, far {kf})"
                                    f"{plain}")
        refine = None if self.refine_side is None else partial(refine_ecc, *grays,
                                                               side=self.refine_side)
        return fit_matches("sift", far_pts, near_pts, far_scale=sf, near_scale=sn,
                           near_shape=near_shape, far_shape=far_shape,
                           threshold_px=self.threshold_px, min_inliers=self.min_inliers,
                           max_spread=self.max_corner_spread,
                           perspective_std=self.perspective_std, refine=refine, details=info)
