"""Each shot's height, measured from the photos: EXIF focal lengths and the registration.

Heights are in half sides of the material square (CONVENTIONS section 1). A pinhole
camera looking down from height z sees that half side as ``f_px / z`` pixels, and the
material square is cut from the near photo, ``side`` pixels wide, so

    z_N = 2 f_N / side,        z_F = z_N * m * f_F / f_N,

where ``f_N``, ``f_F`` are the focal lengths in pixels of the two photos (from the EXIF
35-mm equivalent focal length, taken across the frame's diagonal; most phones include a
digital zoom in it, not all) and ``m`` is the local scale of the far -> near homography at
the square's centre (near pixels per far pixel: a far shot from twice as high shows the
sample half as large). So z_F = 2 m f_F / side: the far height does not depend on the near
photo's focal length. A crop after shooting keeps the EXIF of the whole frame; the pair's
centre ratio K_L, (z_F / z_N)^2 times the exposure ratio, catches large errors of that
kind (:func:`capture_heights`).

Why it matters: the network reads the far photo's level, and a far shot from 11 rather
than 10 is (10/11)^2 as bright. On the held-out files with hand-held shots, telling the
model each far height brings roughness from 1.235x to 1.10x its ideal figure; told with
a 5 % error, 1.14x (``benchmarks/handheld_gap.py --far-error``, MODEL_CARD.md).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from nfp.errors import InputError, check_choice
from nfp.io.photos import Photo

SHOT_HEIGHT_MODES = ("declared", "measured", "auto")  # infer.heights
# The diagonal of the 36 x 24 mm frame a 35-mm equivalent focal length refers to.
FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)
# Measured heights outside these bounds are taken as a failed measurement (a cropped
# photo whose EXIF still describes the whole frame, a wrong focal length): the near shot
# must frame the square from a plausible distance, the far shot must be the farther.
NEAR_RANGE = (0.5, 20.0)
MIN_FAR_OVER_NEAR = 1.2


@dataclass(frozen=True)
class MeasuredHeights:
    """Heights measured from a registered pair, and what they came from.

    Attributes:
        near, far: z_N, z_F in half sides of the material square.
        focal_px: ``(f_N, f_F)`` focal lengths in pixels of each photo.
        scale: the homography's local scale m at the square's centre.
    """

    near: float
    far: float
    focal_px: tuple[float, float]
    scale: float

    def to_json(self) -> dict[str, float | list[float]]:
        return {**asdict(self), "focal_px": list(self.focal_px)}


def focal_px(photo: Photo) -> float | None:
    """The photo's focal length in pixels from its EXIF 35-mm equivalent, or ``None``."""
    f35 = photo.exif.get("focal_35mm")
    if not f35:
        return None
    w, h = photo.size
    return float(f35) * math.hypot(w, h) / FULL_FRAME_DIAGONAL_MM


def homography_scale(H: np.ndarray, near_point: tuple[float, float]) -> float:
    """sqrt |det J| of the far -> near homography ``H`` ``(3, 3)`` at the far point that
    maps to ``near_point`` ``(x, y)`` (near pixels): near pixels per far pixel there."""
    H = np.asarray(H, dtype=np.float64)
    far = np.linalg.solve(H, np.array([near_point[0], near_point[1], 1.0]))
    x = far / far[2]
    w = float(H[2] @ x)
    mapped = (H[:2] @ x) / w
    jac = (H[:2, :2] - np.outer(mapped, H[2, :2])) / w
    return math.sqrt(abs(float(np.linalg.det(jac))))


def measure_heights(near: Photo, far: Photo, H: np.ndarray,
                    square: tuple[int, int, int]) -> tuple[MeasuredHeights | None, str]:
    """The shots' heights of a registered pair, or ``None`` and why not.

    Args:
        near, far: the photos (their EXIF and pixel sizes).
        H: far -> near homography ``(3, 3)`` in full-resolution pixels.
        square: ``(x0, y0, side)`` of the material square in near-photo pixels.
    """
    f_n, f_f = focal_px(near), focal_px(far)
    if f_n is None or f_f is None:
        missing = [p.path.name for p, f in ((near, f_n), (far, f_f)) if f is None]
        return None, f"no EXIF 35-mm equivalent focal length in {' and '.join(missing)}"
    x0, y0, side = square
    if side < 1:
        return None, "no material square to measure"
    m = homography_scale(H, (x0 + (side - 1) / 2, y0 + (side - 1) / 2))
    z_n = 2 * f_n / side
    z_f = z_n * m * f_f / f_n
    if not NEAR_RANGE[0] <= z_n <= NEAR_RANGE[1]:
        return None, (f"the measured near height {z_n:.2f} is outside {list(NEAR_RANGE)} "
                      "half sides (a cropped photo, or a wrong EXIF focal length?)")
    if z_f < MIN_FAR_OVER_NEAR * z_n:
        return None, (f"the measured far height {z_f:.2f} is not above {MIN_FAR_OVER_NEAR:g}x "
                      f"the near one ({z_n:.2f}): were the shots taken as near and far?")
    return MeasuredHeights(z_n, z_f, (f_n, f_f), m), "EXIF focal lengths and the registration"


@dataclass(frozen=True)
class ShotHeights:
    """The heights a pair is run with (``near``, ``far``) and where they came from."""

    near: float
    far: float
    mode: str  # infer.heights
    declared: tuple[float, float]  # capture.near, capture.far
    measured: MeasuredHeights | None
    source: str

    def to_json(self) -> dict[str, object]:
        return {"mode": self.mode, "declared": list(self.declared),
                "measured": None if self.measured is None else self.measured.to_json(),
                "source": self.source}


def kl_factor(kl: float, heights: tuple[float, float], exposure_ratio: float) -> float:
    """How far (a factor >= 1) a pair's centre ratio K_L is from the (z_F / z_N)^2 x
    exposure ratio that ``heights`` imply (CONVENTIONS section 4); NaN when ``kl`` is."""
    factor = max(kl, 1e-12) / ((heights[1] / heights[0]) ** 2 * exposure_ratio)
    return max(factor, 1 / factor)


def capture_heights(mode: str, near: Photo, far: Photo, H: np.ndarray,
                    square: tuple[int, int, int], declared: tuple[float, float],
                    kl: float = math.nan, exposure_ratio: float = 1.0,
                    kl_tolerance: float = 2.0) -> ShotHeights:
    """The heights to run a pair with: ``declared``, the configured ``capture.near``,
    ``capture.far``; ``measured``, those of :func:`measure_heights`, and an error where
    they cannot be measured; ``auto``, measured where they can be, else declared.

    The pair's centre ratio ``kl`` (NaN: not measurable) cross-checks a measurement: one
    that misses it by more than ``kl_tolerance`` squared (the heights' ratio more than
    ``kl_tolerance`` off: a cropped photo, a focal length recorded without its digital
    zoom) where the declared heights miss it by at most ``kl_tolerance`` counts as failed.
    The margin is wide because the ratio itself is biased by the shots' sideways offsets
    on glossy samples (a highlight under one flash but not the other): simulated hand-held
    pairs of the held-out and validation files read 0.36-1.16x the true ratio.

    Raises:
        InputError: ``measured`` and the photos do not tell the heights.
    """
    check_choice("infer.heights", mode, SHOT_HEIGHT_MODES)
    configured = "declared (capture.near, capture.far)"
    if mode == "declared":
        return ShotHeights(*declared, mode, declared, None, configured)
    found, why = measure_heights(near, far, H, square)
    if found is not None:
        off = kl_factor(kl, (found.near, found.far), exposure_ratio)
        if (off > kl_tolerance**2
                and kl_factor(kl, declared, exposure_ratio) <= kl_tolerance):
            why = (f"the measured heights {found.near:.2f} and {found.far:.2f} miss the photos' "
                   f"centre brightness ratio K_L={kl:.2f} by {off:.1f}x, the declared ones do "
                   "not (a cropped photo, or a focal length recorded without its zoom?)")
            found = None
    if found is None:
        if mode == "measured":
            raise InputError(near.path, f"cannot measure the shots' heights: {why} "
                             "(infer.heights=auto falls back to capture.near/far)")
        return ShotHeights(*declared, mode, declared, None, f"{configured}: {why}")
    return ShotHeights(found.near, found.far, mode, declared, found, why)
