"""SIFT features, Lowe's ratio test and a MAGSAC++ homography (the default, offline).

Detection runs at a bounded size (``max_side``); the homography is fitted in those
frames, polished by least squares over the inliers and brought back to full resolution
(:func:`nfp.registration.fit_matches`).
"""

from __future__ import annotations

import cv2
import numpy as np

from nfp.errors import ConfigError
from nfp.registration import Registration, RegistrationError, downscale, fit_matches, to_gray8
from nfp.registry import register


@register("registration", "sift")
class SiftRegistration:
    """Args:
        max_side: long side (px) of the images the detector sees; ``None``: full size.
        ratio: Lowe's ratio test threshold (best / second-best descriptor distance).
        min_inliers: fewer inliers than this is a failure.
        threshold_px: MAGSAC++ inlier threshold, in near pixels at detection size.
        max_features: keypoints kept per image (strongest first), 0 for all.
    """

    def __init__(self, max_side: int | None = 1600, ratio: float = 0.75, min_inliers: int = 12,
                 threshold_px: float = 2.0, max_features: int = 20000) -> None:
        if not 0 < ratio < 1:
            raise ConfigError(f"registration=sift: ratio must be in (0, 1), got {ratio}")
        self.max_side, self.ratio, self.min_inliers = max_side, ratio, min_inliers
        self.threshold_px, self.max_features = threshold_px, max_features

    def __call__(self, near: np.ndarray, far: np.ndarray) -> Registration:
        sift = cv2.SIFT_create(nfeatures=self.max_features)
        found = []
        for img in (near, far):
            small, scale = downscale(to_gray8(img), self.max_side)
            kps, desc = sift.detectAndCompute(small, None)
            found.append((kps, desc, scale))
        (kn, dn, sn), (kf, df, sf) = found
        if len(kn) < 2 or len(kf) < 2:
            raise RegistrationError("sift", f"too few keypoints (near {len(kn)}, far {len(kf)}): "
                                    "blank, blurred or badly exposed photo?")
        pairs = cv2.FlannBasedMatcher({"algorithm": 1, "trees": 4}, {"checks": 64}).knnMatch(
            df, dn, k=2)
        good = [m for m, n in (p for p in pairs if len(p) == 2) if m.distance < self.ratio * n.distance]
        need = max(4, self.min_inliers)
        if len(good) < need:
            raise RegistrationError("sift", f"only {len(good)} matches after the ratio test "
                                    f"(need >= {need}; keypoints: near {len(kn)}, far {len(kf)})")
        far_pts = np.float64([kf[m.queryIdx].pt for m in good])
        near_pts = np.float64([kn[m.trainIdx].pt for m in good])
        return fit_matches("sift", far_pts, near_pts, far_scale=sf, near_scale=sn,
                           near_shape=near.shape, far_shape=far.shape,
                           threshold_px=self.threshold_px, min_inliers=self.min_inliers,
                           details={"keypoints": [len(kn), len(kf)], "matches": len(good)})
