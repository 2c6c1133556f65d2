"""From two photos to a registered capture pair at the network's working resolution.

The whole near photo is the material area (Sec. 3.2.3). The far photo is registered
onto it (a ``registration`` plugin), then both are cut to the largest square centred on
the near photo that the registered far photo covers, and resampled to ``resolution``
pixels: pixel (i, j) of both images then sees the same point of the sample square.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
import torch
from torch import Tensor

from nfp.capture import quality as qc
from nfp.capture.registration import Registration, RegistrationError, warp_to_near
from nfp.errors import InputError
from nfp.io.photos import Photo

# The material square must keep at least this share of the near photo's short side.
MIN_COVERAGE = 0.5


@dataclass
class AlignedPair:
    """A registered near/far pair and what was measured on the way.

    Attributes:
        near, far: linear captures ``(1, 3, N, N)``, N = the working resolution.
        registration: far -> near homography and its fit.
        far_registered: the far photo in the near photo's frame ``(H, W, 3)``.
        square: ``(x0, y0, side)`` of the material square in near-photo pixels.
        checks: quality checks so far.
    """

    near: Tensor
    far: Tensor
    registration: Registration
    far_registered: np.ndarray
    square: tuple[int, int, int]
    checks: list[qc.Check] = field(default_factory=list)

    def report(self) -> dict[str, Any]:
        x0, y0, side = self.square
        return {"registration": self.registration.to_json(),
                "material_square_px": {"x0": x0, "y0": y0, "side": side}}


def size_checks(near: Photo, far: Photo, q: qc.QualityConfig) -> list[qc.Check]:
    """Each photo's size against ``q.min_side``.

    Raises:
        InputError: a photo too small to use, naming it (registration and the other
            checks would only report its symptoms, e.g. too few keypoints).
    """
    checks = []
    for name, photo in (("near", near), ("far", far)):
        checks.append(qc.photo_size(name, photo.linear, q))
        qc.raise_on_errors(checks[-1:], str(photo.path))
    return checks


def photo_checks(near: Photo, far: Photo, q: qc.QualityConfig) -> list[qc.Check]:
    """Checks on the photos before registration: size (:func:`size_checks`, raising),
    exposure, blur, one photo twice."""
    checks = [*size_checks(near, far, q), qc.identical(near.linear, far.linear, q)]
    for name, photo in (("near", near), ("far", far)):
        checks += [qc.saturation(name, photo.linear, q), qc.darkness(name, photo.linear, q),
                   qc.sharpness(name, photo.linear, q)]
    return checks


def material_square(valid: np.ndarray) -> tuple[int, int, int]:
    """``(x0, y0, side)`` of the largest square centred on ``valid`` ``(H, W)`` that lies
    wholly where ``valid`` is true (binary search on a summed-area table)."""
    h, w = valid.shape
    table = cv2.integral(valid.astype(np.uint8))

    def square(side: int) -> tuple[int, int, int]:
        return (w - side) // 2, (h - side) // 2, side

    def covered(side: int) -> bool:
        x0, y0, s = square(side)
        total = table[y0 + s, x0 + s] - table[y0, x0 + s] - table[y0 + s, x0] + table[y0, x0]
        return int(total) == s * s

    lo, hi = 0, min(h, w)
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if covered(mid):
            lo = mid
        else:
            hi = mid - 1
    return square(lo)


def _resample(image: np.ndarray, square: tuple[int, int, int], resolution: int) -> Tensor:
    x0, y0, side = square
    crop = image[y0 : y0 + side, x0 : x0 + side]
    interp = cv2.INTER_AREA if side >= resolution else cv2.INTER_CUBIC
    out = cv2.resize(crop, (resolution, resolution), interpolation=interp)
    return torch.from_numpy(np.clip(out, 0, None)).permute(2, 0, 1)[None].float()


# infer.resolution=native: the material square's own side, at most this (memory: a
# 4096-px estimate peaks at 3.8 GB, benchmarks/README.md "High-resolution maps")
NATIVE_MAX = 4096


def align(near: Photo, far: Photo, registrar: Any, resolution: int | None,
          q: qc.QualityConfig) -> AlignedPair:
    """Register ``far`` onto ``near``, cut the material square, resample both to
    ``resolution`` px (``None``: the square's own side, at most :data:`NATIVE_MAX`).

    Raises:
        InputError: registration failed (each tried method's reason), the photos do not
            show the same material, or they overlap too little.
    """
    try:
        reg = registrar(near.linear, far.linear)
    except RegistrationError as e:
        raise InputError(far.path, f"cannot be registered onto {near.path.name}: {e}") from None
    warped, valid = warp_to_near(far.linear, reg.H, near.linear.shape[:2])
    checks = [qc.registration_inliers(reg.inliers, q),
              qc.similarity(near.linear, warped, valid, q)]
    qc.raise_on_errors(checks, str(far.path))
    square = material_square(valid)
    short = min(near.linear.shape[:2])
    if square[2] < MIN_COVERAGE * short:
        raise InputError(far.path, f"the registered far photo covers only a {square[2]} px "
                         f"square of the near photo ({square[2] / short:.0%} of its short "
                         "side): frame the same area in both shots")
    if resolution is None:
        resolution = min(square[2], NATIVE_MAX)
    near_t, far_t = _resample(near.linear, square, resolution), _resample(warped, square,
                                                                          resolution)
    checks.append(qc.highlight_offset(near_t[0].permute(1, 2, 0).numpy(),
                                      far_t[0].permute(1, 2, 0).numpy(), q))
    return AlignedPair(near_t, far_t, reg, warped, square, checks)


def measured_kl(near: Tensor, far: Tensor, k_theta: Tensor | None = None,
                clip_level: float = 0.98, count: int = 256) -> float:
    """K_L from the pair itself: the median of I_N / (K_theta^3 I_F) over the ``count``
    pixels nearest the centre (CONVENTIONS section 4).

    Near the centre both shots see the sample from almost the same direction, so the
    ratio holds for any BRDF; farther out a specular lobe moves it (seen: 5.3 against the
    true 17.1 over the whole image of a glossy procedural material), and so does the rim
    of a saturated highlight (unsaturated near pixels there are the dimmer ones). NaN (not
    measurable) when any of those pixels is saturated or black in either photo.

    Args:
        near, far: registered linear photos ``(1, 3, H, W)``.
        k_theta: cos_N / cos_F ``(1, 1, H, W)``; ``None``: 1, which needs no heights. Over
            the 256 pixels nearest the centre K_theta^3 is 0.999 at 256 px for a near
            height of 2.4 and 0.997 for 1.2 (at 64 px, 0.99 and 0.96).
    """
    n, f = near[0].mean(0), far[0].mean(0)
    ok = (near[0].amax(0) < clip_level) & (far[0].amax(0) < clip_level) & (f > 0.002)
    h, w = n.shape
    ys = torch.arange(h, dtype=torch.float32) - (h - 1) / 2
    xs = torch.arange(w, dtype=torch.float32) - (w - 1) / 2
    nearest = (ys[:, None] ** 2 + xs[None, :] ** 2).flatten().argsort()[: min(count, h * w)]
    if not bool(ok.flatten()[nearest].all()):
        return float("nan")
    gain = f if k_theta is None else f * k_theta[0, 0] ** 3
    ratio = n / gain.clamp_min(1e-6)
    return float(ratio.flatten()[nearest].median())


def overlay(near: np.ndarray, far_registered: np.ndarray, gamma: float = 2.2,
            squares: int = 8) -> np.ndarray:
    """A checkerboard of the near photo and the registered far photo ``(H, W, 3)``, each
    brightness-matched, for checking registration by eye (edges must line up)."""
    def norm(img: np.ndarray) -> np.ndarray:
        enc = np.clip(img, 0, 1) ** (1 / gamma)
        return enc / max(float(np.percentile(enc, 99)), 1e-6)
    a, b = norm(near), norm(far_registered)
    h, w = a.shape[:2]
    cell = max(1, min(h, w) // squares)
    yy, xx = np.mgrid[0:h, 0:w]
    board = ((yy // cell + xx // cell) % 2 == 0)[..., None]
    return np.clip(np.where(board, a, b), 0, 1).astype(np.float32)
