"""Fiducial markers (ArUco / AprilTag) seen in both photos.

For textureless or repetitive samples, print markers of one dictionary on the board
around the sample, where both photos see them (for the near photo, at its edges).
Markers are matched by id; the 4 sub-pixel corners of every common marker are the
correspondences of a RANSAC homography, polished by least squares
(:func:`nfp.capture.registration.fit_matches`). One common marker is enough in principle;
markers spread around the sample pin the perspective down far better.
"""

from __future__ import annotations

import cv2
import numpy as np

from nfp.capture.registration import (
    Registration,
    RegistrationError,
    downscale,
    fit_matches,
    to_gray8,
)
from nfp.errors import ConfigError
from nfp.registry import register

DICTIONARIES = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))


@register("registration", "markers")
class MarkerRegistration:
    """Args:
        dictionary: OpenCV marker dictionary (``DICT_APRILTAG_36h11``, ``DICT_4X4_50``, ...).
        max_side: long side (px) of the images the detector sees; ``None``: full size.
        threshold_px: RANSAC inlier threshold, in near pixels at detection size.
        min_markers: common markers needed (each gives 4 correspondences).
    """

    def __init__(self, dictionary: str = "DICT_APRILTAG_36h11", max_side: int | None = 2048,
                 threshold_px: float = 3.0, min_markers: int = 1) -> None:
        if dictionary not in DICTIONARIES:
            raise ConfigError(f"registration=markers: unknown dictionary '{dictionary}'; "
                              f"known: {', '.join(DICTIONARIES)}")
        self.dictionary, self.max_side = dictionary, max_side
        self.threshold_px, self.min_markers = threshold_px, max(1, min_markers)
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        self._detector = cv2.aruco.ArucoDetector(
            cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), params)

    def _detect(self, img: np.ndarray) -> tuple[dict[int, np.ndarray], np.ndarray]:
        """Marker id -> ``(4, 2)`` corners at detection size, and the scaling matrix.
        An id seen twice is ambiguous and dropped."""
        small, scale = downscale(to_gray8(img), self.max_side)
        corners, ids, _ = self._detector.detectMarkers(small)
        flat = [] if ids is None else ids.ravel().tolist()
        found = {i: c.reshape(4, 2) for i, c in zip(flat, corners, strict=True)
                 if flat.count(i) == 1}
        return found, scale

    def __call__(self, near: np.ndarray, far: np.ndarray) -> Registration:
        (near_m, sn), (far_m, sf) = self._detect(near), self._detect(far)
        common = sorted(near_m.keys() & far_m.keys())
        if len(common) < self.min_markers:
            raise RegistrationError("markers", f"{len(common)} {self.dictionary} marker(s) seen in "
                                    f"both photos (need >= {self.min_markers}); near ids: "
                                    f"{sorted(near_m)}, far ids: {sorted(far_m)}")
        far_pts = np.concatenate([far_m[i] for i in common])
        near_pts = np.concatenate([near_m[i] for i in common])
        return fit_matches("markers", far_pts, near_pts, far_scale=sf, near_scale=sn,
                           near_shape=near.shape, far_shape=far.shape,
                           threshold_px=self.threshold_px, min_inliers=4,
                           estimator=cv2.RANSAC, details={"marker_ids": common})
