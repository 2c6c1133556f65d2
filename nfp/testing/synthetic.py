"""Synthetic photo pairs with a known homography, for tests and benchmarks.

:func:`synthetic_pair` renders a near and a far photo of a scene (a sample on a table,
in a frame, or among markers) through a random hand-held view (:func:`random_view`),
with flash falloff, gain, noise and JPEG (:func:`photo_finish`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from nfp.capture.registration import Shape, apply_homography, outline, scale_matrix, signed_area


@dataclass
class SyntheticPair:
    """A near/far pair rendered from a scene with a known far -> near homography ``H``.

    ``near`` and ``far`` are float32 ``(h, w, 3)`` linear RGB in [0, 1].
    """

    near: np.ndarray
    far: np.ndarray
    H: np.ndarray


def random_view(rng: np.random.Generator, near_shape: Shape, *,
                scale: tuple[float, float] = (0.5, 2.0), rotation_deg: float = 30.0,
                perspective: float = 0.06, margin: tuple[float, float] = (0.08, 0.25),
                far_aspect: float = 4 / 3) -> tuple[np.ndarray, tuple[int, int]]:
    """A random hand-held far view of the near image's area.

    The near outline is scaled (log-uniform in ``scale``: far size / near size), rotated
    (uniform in +-``rotation_deg``), its corners jittered (uniform, +-``perspective`` of
    the side) for perspective, and framed by a ``far_aspect`` photo (landscape or portrait
    like the sample) with a table margin of ``margin`` (uniform, share of the sample's
    extent) on its tighter side.

    Returns:
        the far -> near homography and the far photo's ``(h, w)``.
    """
    near_q = outline(near_shape)
    s = math.exp(rng.uniform(math.log(scale[0]), math.log(scale[1])))
    a = math.radians(rng.uniform(-rotation_deg, rotation_deg))
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    centred = (near_q - near_q.mean(0)) * s
    side = math.sqrt(abs(signed_area(centred)))
    quad = centred @ rot.T + rng.uniform(-perspective, perspective, (4, 2)) * side
    extent = quad.max(0) - quad.min(0)
    aspect = far_aspect if extent[0] >= extent[1] else 1 / far_aspect
    size = extent * (1 + 2 * rng.uniform(*margin))
    size = np.maximum(size, [size[1] * aspect, size[0] / aspect])
    fw, fh = (math.ceil(v) for v in size)
    quad += np.array([fw, fh]) / 2 - 0.5 - (quad.max(0) + quad.min(0)) / 2
    H = cv2.getPerspectiveTransform(quad.astype(np.float32), near_q.astype(np.float32))
    return H.astype(np.float64), (fh, fw)


def preimage_pad(H: np.ndarray, far_shape: Shape, near_shape: Shape) -> int:
    """Margin (px) around the near area that the far photo sees (for building scenes)."""
    pts = apply_homography(H, outline(far_shape))
    h, w = near_shape[:2]
    over = np.r_[-pts.min(0), pts.max(0) - [w, h]].max()
    return int(min(math.ceil(max(over, 0.0)) + 8, max(h, w)))


def flash_falloff(shape: Shape, height: float, half_px: float) -> np.ndarray:
    """``(h, w, 1)`` irradiance times Lambert cosine, ``(height / d)^3``, of a flash at
    ``height`` above the image centre, in units of ``half_px`` pixels (half the sample)."""
    h, w = shape[:2]
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xs - (w - 1) / 2) ** 2 + (ys - (h - 1) / 2) ** 2) / half_px**2
    return ((height**2 / (height**2 + r2)) ** 1.5)[..., None].astype(np.float32)


def photo_finish(img: np.ndarray, rng: np.random.Generator, *, gain: float, noise: float,
                 jpeg_quality: int | None) -> np.ndarray:
    """A linear ``(h, w, 3)`` image as a camera would deliver it: exposure ``gain``, sensor
    noise (shot noise ``noise * sqrt(x)`` plus read noise ``noise / 4``), clipping and a
    JPEG round trip (gamma 2.2, 8 bit) at ``jpeg_quality`` (``None``: none)."""
    x = np.asarray(img, np.float32) * np.float32(gain)
    sigma = cv2.sqrt(np.clip(x, 0, None, out=np.empty_like(x))) * np.float32(noise)
    x += (sigma + np.float32(noise / 4)) * rng.standard_normal(x.shape, dtype=np.float32)
    np.clip(x, 0, 1, out=x)
    if jpeg_quality is None:
        return x
    bgr = np.round(cv2.pow(x[..., ::-1], 1 / 2.2) * 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    assert ok
    lut = (np.arange(256, dtype=np.float32) / 255) ** np.float32(2.2)
    return lut[cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1]]


def table_texture(shape: Shape, rng: np.random.Generator, level: float = 0.25) -> np.ndarray:
    """A ``(h, w, 3)`` wood-like table top: low-frequency grain around ``level``."""
    h, w = shape[:2]
    small = rng.standard_normal((max(2, h // 48), max(2, w // 6), 1)).astype(np.float32)
    grain = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)[..., None]
    tint = np.array([1.0, 0.8, 0.6], np.float32)
    return np.clip(level * (1 + 0.25 * grain) * tint, 0, 1).astype(np.float32)


def synthetic_pair(scene: np.ndarray, pad: int, near_shape: Shape, H: np.ndarray,
                   far_shape: Shape, rng: np.random.Generator, *,
                   gain: tuple[float, float] = (0.6, 1.4), noise: float = 0.01,
                   jpeg_quality: tuple[int, int] | None = (85, 95),
                   heights: tuple[float, float] = (4.0, 12.0)) -> SyntheticPair:
    """Photograph a scene from the near view and from the far view ``H``.

    Args:
        scene: ``(h + 2 pad, w + 2 pad, 3)`` linear radiance in the near frame, offset by
            ``pad`` (the sample and what surrounds it); :func:`preimage_pad` says how
            much surround the far view needs.
        near_shape: ``(h, w)`` of the near photo: ``scene[pad:pad + h, pad:pad + w]``.
        H: far -> near homography; far_shape: the far photo's ``(h, w)``.
        gain: range of the random exposure change of each photo.
        noise: sensor noise level (:func:`photo_finish`).
        jpeg_quality: range of the JPEG quality, ``None`` for no compression.
        heights: flash heights of the near and far shot (the flash falloff).

    The far photo is rendered with up to 4x supersampling (a camera integrates over
    its pixels; plain bilinear minification would alias).
    """
    h, w = near_shape[:2]
    fh, fw = far_shape[:2]
    near = scene[pad:pad + h, pad:pad + w] * flash_falloff((h, w), heights[0], w / 2)
    lit = scene * flash_falloff(scene.shape, heights[1], w / 2)
    # Supersample by about twice the minification (near px per far px) of the far view.
    minification = math.sqrt(abs(np.linalg.det(H[:2, :2] / H[2, 2])))
    k = int(np.clip(math.ceil(2 * minification), 1, 4))
    shift = np.array([[1.0, 0, pad], [0, 1.0, pad], [0, 0, 1.0]])
    to_hi = scale_matrix((fh, fw), (fh * k, fw * k))
    hi = cv2.warpPerspective(lit, shift @ H @ np.linalg.inv(to_hi), (fw * k, fh * k),
                             flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                             borderMode=cv2.BORDER_REFLECT)
    far = hi if k == 1 else cv2.resize(hi, (fw, fh), interpolation=cv2.INTER_AREA)

    def finish(img: np.ndarray) -> np.ndarray:
        q = None if jpeg_quality is None else int(rng.integers(jpeg_quality[0],
                                                                jpeg_quality[1] + 1))
        return photo_finish(img, rng, gain=float(rng.uniform(*gain)), noise=noise,
                            jpeg_quality=q)

    return SyntheticPair(finish(near), finish(far), np.asarray(H, np.float64))


def fit_texture(texture: np.ndarray, shape: Shape, mean: float | None = 0.18) -> np.ndarray:
    """A ``(h, w, 3)`` texture resized (bicubic up, area down) to ``shape``'s ``(h, w)``,
    scaled to ``mean`` (an auto-exposed photo; ``None``: as is) and clipped to [0, 1]."""
    h, w = shape[:2]
    up = h * w > texture.shape[0] * texture.shape[1]
    out = cv2.resize(np.asarray(texture, np.float32), (w, h),
                     interpolation=cv2.INTER_CUBIC if up else cv2.INTER_AREA)
    if mean is not None:
        out *= np.float32(mean / max(float(out.mean()), 1e-6))
    return np.clip(out, 0, 1)


def table_scene(sample: np.ndarray, pad: int, rng: np.random.Generator,
                level: float = 0.25) -> np.ndarray:
    """The ``(h, w, 3)`` sample on a table, ``pad`` px of table on each side."""
    h, w = sample.shape[:2]
    scene = table_texture((h + 2 * pad, w + 2 * pad), rng, level)
    scene[pad:pad + h, pad:pad + w] = sample
    return scene


def framed_scene(sample: np.ndarray, pad: int, rng: np.random.Generator, *, frame_px: int,
                 inset_px: int = 0, frame_level: float = 0.02, ground_level: float = 0.6
                 ) -> np.ndarray:
    """The sample in a square frame on a contrasting ground (the ``corner_box`` setup).

    The frame's inner edge lies ``inset_px`` inside the near image's outline (0: just
    outside it, the frame is not in the near photo), its band is ``frame_px`` wide.
    """
    h, w = sample.shape[:2]
    scene = table_scene(sample, pad, rng, ground_level)
    o, i = pad + inset_px - frame_px, pad + inset_px
    scene[o:pad + h - inset_px + frame_px, o:pad + w - inset_px + frame_px] = frame_level
    scene[i:pad + h - inset_px, i:pad + w - inset_px] = sample[inset_px:h - inset_px,
                                                               inset_px:w - inset_px]
    return scene


def marker_scene(sample: np.ndarray, pad: int, rng: np.random.Generator,
                 dictionary: str = "DICT_APRILTAG_36h11", ids: tuple[int, ...] = tuple(range(8)),
                 side: float = 0.12) -> np.ndarray:
    """The sample on a table with ArUco/AprilTag markers printed along the near image's
    border (corners, then edge midpoints), each ``side`` of the short side plus a white
    quiet zone (the ``markers`` setup)."""
    h, w = sample.shape[:2]
    scene = table_scene(sample, pad, rng)
    aruco = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    m = max(12, round(side * min(h, w)))
    quiet = max(2, m // 6)
    cell = m + 2 * quiet
    spots = [(0, 0), (1, 0), (1, 1), (0, 1), (0.5, 0), (1, 0.5), (0.5, 1), (0, 0.5)]
    for marker_id, (fx, fy) in zip(ids, spots, strict=False):
        x0 = pad + round(fx * (w - cell))
        y0 = pad + round(fy * (h - cell))
        bits = cv2.aruco.generateImageMarker(aruco, marker_id, m, borderBits=1)
        scene[y0:y0 + cell, x0:x0 + cell] = 0.85
        scene[y0 + quiet:y0 + quiet + m, x0 + quiet:x0 + quiet + m] = \
            np.where(bits[..., None] > 127, 0.85, 0.03)
    return scene
