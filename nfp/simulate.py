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
import torch
from PIL import Image

from nfp.render import colocated
from nfp.svbrdf import SVBRDF


@dataclass
class SimulatedPair:
    """Encoded 8-bit photos ``(H, W, 3)`` RGB and the true far -> near homography."""

    near: np.ndarray
    far: np.ndarray
    H: np.ndarray  # (3, 3) far pixels -> near pixels
    far_gain: float  # far exposure / near exposure

    def save(self, folder: Path, quality: int = 95) -> tuple[Path, Path]:
        """``near.jpg`` and ``far.jpg`` with EXIF exposure (1/100 s near, ISO 100, f/2)."""
        paths = []
        for name, img, t in (("near", self.near, 0.01), ("far", self.far, 0.01 * self.far_gain)):
            exif = Image.Exif()
            sub = exif.get_ifd(0x8769)
            sub[33434], sub[33437], sub[34855] = t, 2.0, 100  # time, f-number, ISO
            path = folder / f"{name}.jpg"
            Image.fromarray(img).save(path, exif=exif.tobytes(), quality=quality)
            paths.append(path)
        return paths[0], paths[1]


def _encode(linear: torch.Tensor, gamma: float) -> np.ndarray:
    """``(1, 3, H, W)`` linear -> ``(H, W, 3)`` float display values in [0, 1]."""
    return linear[0].clamp(0, 1).permute(1, 2, 0).numpy() ** (1 / gamma)


def random_homography(size: int, canvas: tuple[int, int], rng: np.random.Generator,
                      max_rotation_deg: float = 20.0, tilt: float = 0.08
                      ) -> np.ndarray:
    """Near-photo pixels -> far-canvas pixels: the sample square lands inside the canvas
    at 50-90% of its short side, rotated and seen slightly obliquely."""
    w, h = canvas
    scale = rng.uniform(0.5, 0.9) * min(w, h) / size
    angle = math.radians(rng.uniform(-max_rotation_deg, max_rotation_deg))
    c, s = math.cos(angle) * scale, math.sin(angle) * scale
    centre = np.array([(size - 1) / 2, (size - 1) / 2])
    to_origin = np.array([[1, 0, -centre[0]], [0, 1, -centre[1]], [0, 0, 1]], float)
    persp = np.array([[1, 0, 0], [0, 1, 0], [*rng.uniform(-tilt, tilt, 2).tolist(), 1]], float)
    persp[2, :2] /= size  # a tilt of `tilt` across the sample
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], float)
    shift = np.array([[1, 0, w / 2 + rng.uniform(-0.05, 0.05) * w],
                      [0, 1, h / 2 + rng.uniform(-0.05, 0.05) * h], [0, 0, 1]], float)
    return shift @ rot @ persp @ to_origin


def jpeg(image: np.ndarray, quality: int) -> np.ndarray:
    """Round trip through JPEG at ``quality``; ``(H, W, 3)`` uint8 RGB in and out."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok, "OpenCV could not encode a JPEG"
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def handheld_photos(m: SVBRDF, h_near: float, h_far: float, seed: int,
                    canvas: tuple[int, int] = (640, 480), lamp_intensity: float = 16.0,
                    gamma: float = 2.2, noise_sigma: float = 0.01, jpeg_quality: int = 92,
                    far_gain: float = 8.0,
                    near_position: tuple[float, float, float] | None = None,
                    far_position: tuple[float, float, float] | None = None) -> SimulatedPair:
    """Photos of ``m`` ``(1, C, N, N)``: near at (0, 0, h_N), far at (0, 0, h_F) (or the
    given hand-held positions), the far one re-framed on a table."""
    rng = np.random.default_rng(seed)
    size = m.resolution[0]
    near_lin = colocated(m, near_position or (0.0, 0.0, h_near), lamp_intensity)
    far_lin = colocated(m, far_position or (0.0, 0.0, h_far), lamp_intensity) * far_gain
    near = _encode(near_lin, gamma)
    far_sample = _encode(far_lin, gamma) * rng.uniform(0.8, 1.2)  # exposure drift
    H = random_homography(size, canvas, rng)
    table = np.full((canvas[1], canvas[0], 3), rng.uniform(0.15, 0.35, 3), np.float32)
    table += cv2.GaussianBlur(rng.normal(0, 0.05, table.shape).astype(np.float32), (0, 0), 3)
    warped = cv2.warpPerspective(far_sample.astype(np.float32), H, canvas,
                                 flags=cv2.INTER_LINEAR)
    inside = cv2.warpPerspective(np.ones((size, size), np.float32), H, canvas,
                                 flags=cv2.INTER_LINEAR)[..., None]
    far = table * (1 - inside) + warped * inside
    photos = []
    for img in (near, far):
        noisy = np.clip(img + rng.normal(0, noise_sigma, img.shape), 0, 1)
        photos.append(jpeg(np.round(noisy * 255).astype(np.uint8), jpeg_quality))
    return SimulatedPair(photos[0], photos[1], np.linalg.inv(H), far_gain)
