"""Synthetic phone photos of a known material, perturbed like a hand-held capture.

The near photo is the rendered near capture itself (the whole photo is the material).
The far photo is the far capture placed on a table by a random homography (a zoom
that keeps the sample about the same size within up to 2x, a rotation, a perspective
tilt), exposed ``far_gain`` times longer (a phone's auto-exposure brightens the dimmer
far shot; the EXIF exposure times written by :meth:`SimulatedPair.save` record it), with
a brightness drift, sensor noise and JPEG compression. Used by the end-to-end tests of
``task=infer``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from nfp.capture.heights import FULL_FRAME_DIAGONAL_MM
from nfp.physics.render import colocated
from nfp.physics.svbrdf import SVBRDF
from nfp.testing.synthetic import photo_finish, random_view, table_texture


@dataclass
class SimulatedPair:
    """Encoded 8-bit photos ``(H, W, 3)`` RGB and the true far -> near homography."""

    near: np.ndarray
    far: np.ndarray
    H: np.ndarray  # (3, 3) far pixels -> near pixels
    far_gain: float  # far exposure / near exposure
    focal_35mm: tuple[int, int] | None = None  # EXIF 35-mm equivalents (near, far)

    def save(self, folder: Path, quality: int = 95) -> tuple[Path, Path]:
        """``near.jpg`` and ``far.jpg`` with EXIF exposure (1/100 s near, ISO 100, f/2) and
        the focal lengths, if any."""
        paths = []
        for i, (name, img, t) in enumerate((("near", self.near, 0.01),
                                            ("far", self.far, 0.01 * self.far_gain))):
            exif = Image.Exif()
            sub = exif.get_ifd(0x8769)
            sub[33434], sub[33437], sub[34855] = t, 2.0, 100  # time, f-number, ISO
            if self.focal_35mm:
                sub[41989] = self.focal_35mm[i]
            path = folder / f"{name}.jpg"
            Image.fromarray(img).save(path, exif=exif.tobytes(), quality=quality)
            paths.append(path)
        return paths[0], paths[1]


def handheld_photos(m: SVBRDF, h_near: float, h_far: float, seed: int,
                    lamp_intensity: float = 16.0, noise: float = 0.01, jpeg_quality: int = 92,
                    far_gain: float = 8.0,
                    near_position: tuple[float, float, float] | None = None,
                    far_position: tuple[float, float, float] | None = None,
                    zoom: float | None = None, exposure_drift: float = 0.2,
                    tilts_deg: tuple[tuple[float, float], tuple[float, float]] | None = None
                    ) -> SimulatedPair:
    """Photos of ``m`` ``(1, C, N, N)``: near at (0, 0, h_N), far at (0, 0, h_F) (or the
    given hand-held positions), the far one re-framed on a table by
    :func:`nfp.testing.synthetic.random_view` (or, with ``zoom``, by :func:`camera_view`)
    and both finished by :func:`nfp.testing.synthetic.photo_finish` (noise, 8-bit JPEG).
    The far exposure differs from the one EXIF records by a factor uniform in
    ``1 +- exposure_drift``.

    ``tilts_deg`` (with ``zoom`` only): the near and the far camera turned by these angles
    (degrees, about their x and y axes) away from looking straight down. A turn about the
    camera's centre changes where each ray lands in the photo, not what it sees (the flash
    turns with it), so each photo is the straight-down one warped by
    :func:`tilt_homography`, with the table where the near photo now shows beyond the
    sample; ``H`` includes both turns."""
    rng = np.random.default_rng(seed)
    size = m.resolution[0]
    positions = (near_position or (0.0, 0.0, h_near), far_position or (0.0, 0.0, h_far))
    linear = [colocated(m, pos, lamp_intensity)[0].permute(1, 2, 0).numpy()
              for pos in positions]
    focal = None
    if zoom is None:
        H, (fh, fw) = random_view(rng, (size, size))  # far -> near
    else:
        H, focal, fh = camera_view(rng, size, positions[0][2], positions[1][2], zoom)
        fw = fh
    near_tilt = np.eye(3)
    if tilts_deg is not None:
        if focal is None:
            raise ValueError("tilts_deg needs zoom (the cameras' focal lengths)")
        near_tilt = tilt_homography(positions[0][2] * size / 2, size, tilts_deg[0])
        far_f = focal[1] * math.hypot(fh, fw) / FULL_FRAME_DIAGONAL_MM
        H = near_tilt @ H @ np.linalg.inv(tilt_homography(far_f, fh, tilts_deg[1]))
        inside_n = cv2.warpPerspective(np.ones((size, size), np.float32), near_tilt,
                                       (size, size), flags=cv2.INTER_LINEAR)[..., None]
        linear[0] = (table_texture((size, size), rng) * (1 - inside_n) + inside_n *
                     cv2.warpPerspective(linear[0], near_tilt, (size, size),
                                         flags=cv2.INTER_LINEAR))
    to_far = np.linalg.inv(H) @ near_tilt
    # Auto-exposure (with some drift) brightens the far sample; the lit table is not dim.
    drift = rng.uniform(1 - exposure_drift, 1 + exposure_drift)
    far_sample = linear[1] * np.float32(far_gain * drift)
    warped = cv2.warpPerspective(far_sample, to_far, (fw, fh), flags=cv2.INTER_LINEAR)
    inside = cv2.warpPerspective(np.ones((size, size), np.float32), to_far, (fw, fh),
                                 flags=cv2.INTER_LINEAR)[..., None]
    far = table_texture((fh, fw), rng) * (1 - inside) + warped * inside
    photos = [photo_finish(img, rng, gain=1.0, noise=noise, jpeg_quality=jpeg_quality)
              for img in (linear[0], far)]
    encoded = [np.round(np.clip(x, 0, 1) ** (1 / 2.2) * 255).astype(np.uint8) for x in photos]
    return SimulatedPair(encoded[0], encoded[1], H, far_gain, focal)


def tilt_homography(focal_px: float, side: int, angles_deg: tuple[float, float]) -> np.ndarray:
    """``(3, 3)``: where a square ``side``-px photo's pixels go when its pinhole camera
    (``focal_px``, centred principal point) turns about its centre by ``angles_deg``
    about its x and then its y axis: ``K R K^-1``."""
    a, b = (math.radians(float(v)) for v in angles_deg)
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    c = (side - 1) / 2
    K = np.array([[focal_px, 0, c], [0, focal_px, c], [0, 0, 1]])
    T = K @ rx @ ry @ np.linalg.inv(K)
    return T / T[2, 2]


# The largest share of the far photo's side the camera-framed sample may fill (the rest
# is table, and a rotated sample must stay inside the frame).
MAX_FAR_SHARE = 0.7


def camera_view(rng: np.random.Generator, size: int, z_near: float, z_far: float,
                zoom: float) -> tuple[np.ndarray, tuple[int, int], int]:
    """The far -> near homography ``(3, 3)`` of a square far photo taken by a pinhole
    camera at ``z_far`` with ``zoom`` times the near shot's focal length, the EXIF 35-mm
    equivalents (integers, as EXIF stores them) of the near and the far shot, and the far
    photo's side.

    The near photo is the sample square, ``size`` px: its camera's focal length is
    ``z_near * size / 2`` px, which its EXIF records rounded. The far camera's focal length
    is the one its EXIF records, so a measured far height is exact and a measured near
    height carries the near focal length's rounding. The sample fills about
    ``zoom * z_near / z_far`` of the far photo's side, centred and rotated by up to 10
    degrees, at about the near photo's pixels across it (a phone's photos are much larger
    than the working resolution).

    Raises:
        ValueError: the sample would not fit in the far photo.
    """
    share = zoom * z_near / z_far
    if not 0 < share <= MAX_FAR_SHARE:
        raise ValueError(f"the sample would fill {share:.2f} of the far photo: choose a zoom "
                         f"that keeps it under {MAX_FAR_SHARE}")
    far_size = math.ceil(size / share)
    to_mm = FULL_FRAME_DIAGONAL_MM / math.hypot(size, size)
    f_near = round(z_near * size / 2 * to_mm)
    f_far = round(f_near * zoom)
    # far px per near px: the sample's half side is f_px / z in the far photo and size / 2
    # in the near one
    f_far_px = f_far * math.hypot(far_size, far_size) / FULL_FRAME_DIAGONAL_MM
    s = f_far_px / z_far / (size / 2)
    a = math.radians(rng.uniform(-10.0, 10.0))
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]) / s
    H = np.eye(3)
    H[:2, :2] = rot
    H[:2, 2] = (size - 1) / 2 - rot @ np.full(2, (far_size - 1) / 2)
    return H, (f_near, f_far), far_size
