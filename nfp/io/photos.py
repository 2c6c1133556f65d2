"""Photos of real captures: decoding to linear RGB, EXIF orientation and exposure.

JPEG, PNG (8/16-bit) and TIFF files hold display-encoded values and are decoded with
``x ** gamma`` (2.2, CONVENTIONS section 3); EXR files are taken as linear. The EXIF
orientation tag is applied (phones store portrait shots as rotated landscape pixels),
grayscale is replicated to RGB and an alpha channel is dropped (a photo's alpha carries
no reflectance). Exposure metadata (shutter time, ISO, f-number) gives the exposure
ratio of a near/far pair, which K_L needs when the two shots were not exposed alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from nfp.errors import InputError
from nfp.io import read_image

# EXIF tags (EXIF 2.3): orientation in IFD0, the exposure triplet in the Exif sub-IFD.
_ORIENTATION, _EXIF_IFD = 274, 0x8769
_EXPOSURE_TAGS = {"exposure_time": 33434, "f_number": 33437, "iso": 34855,
                  "focal_mm": 37386, "focal_35mm": 41989}
_LINEAR_SUFFIXES = (".exr",)


@dataclass
class Photo:
    """A decoded photo.

    Attributes:
        path: the file it came from.
        linear: linear RGB ``(H, W, 3)`` float32 (not clipped for EXR).
        exif: orientation and exposure facts found in the file (may be empty).
        notes: what loading changed (orientation applied, alpha dropped, ...).
    """

    path: Path
    linear: np.ndarray
    exif: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return self.linear.shape[1], self.linear.shape[0]

    @property
    def exposure(self) -> float | None:
        """Relative exposure ``t * ISO / N^2`` from EXIF, or ``None`` when incomplete."""
        e = self.exif
        if not all(e.get(k) for k in ("exposure_time", "iso", "f_number")):
            return None
        return e["exposure_time"] * e["iso"] / e["f_number"] ** 2


def apply_orientation(image: np.ndarray, orientation: int) -> np.ndarray:
    """Turn stored pixels ``(H, W, C)`` upright for an EXIF orientation value (1..8)."""
    ops = {
        1: lambda a: a,
        2: lambda a: a[:, ::-1],
        3: lambda a: a[::-1, ::-1],
        4: lambda a: a[::-1],
        5: lambda a: a.transpose(1, 0, 2),
        6: lambda a: np.rot90(a, -1),
        7: lambda a: np.rot90(a, -1)[::-1],
        8: lambda a: np.rot90(a, 1),
    }
    return np.ascontiguousarray(ops.get(int(orientation), ops[1])(image))


def read_exif(path: Path) -> dict[str, float]:
    """Orientation and exposure facts of a JPEG/PNG/TIFF file (empty when it has none)."""
    try:
        with Image.open(path) as im:
            exif = im.getexif()
    except (UnidentifiedImageError, OSError):
        return {}
    facts: dict[str, float] = {}
    if exif.get(_ORIENTATION):
        facts["orientation"] = int(exif[_ORIENTATION])
    sub = exif.get_ifd(_EXIF_IFD)
    for name, tag in _EXPOSURE_TAGS.items():
        value = sub.get(tag, exif.get(tag))
        if isinstance(value, tuple | list):  # ISO may come as a sequence
            value = value[0] if value else None
        try:
            if value is not None and float(value) > 0:
                facts[name] = float(value)
        except (TypeError, ValueError, ZeroDivisionError):
            continue
    return facts


def load_photo(path: str | Path, gamma: float = 2.2) -> Photo:
    """Read a capture photo as linear RGB.

    Args:
        path: a JPEG, PNG, TIFF or EXR file.
        gamma: the display encoding of non-EXR files (decoded with ``x ** gamma``).

    Raises:
        InputError: naming the file: missing, unreadable, truncated, NaN values, or not
            an image with 1, 2 (gray + alpha), 3 or 4 channels.
    """
    path = Path(path).expanduser()
    image = read_image(path)
    notes: list[str] = []
    linear_file = path.suffix.lower() in _LINEAR_SUFFIXES
    exif = {} if linear_file else read_exif(path)
    channels = image.shape[2]
    if channels in (2, 4):
        if float(image[..., -1].min()) < 1.0:
            notes.append("alpha channel dropped (a photo's transparency is ignored)")
        image = image[..., :-1]
    if image.shape[2] == 1:
        image = np.repeat(image, 3, axis=2)
        notes.append("grayscale photo replicated to RGB")
    if image.shape[2] != 3:
        raise InputError(path, f"has {channels} channels; expected gray, RGB or RGBA")
    orientation = int(exif.get("orientation", 1))
    if orientation != 1:
        image = apply_orientation(image, orientation)
        notes.append(f"EXIF orientation {orientation} applied")
    if not linear_file:
        image = np.clip(image, 0.0, 1.0) ** np.float32(gamma)
    return Photo(path, np.ascontiguousarray(image, dtype=np.float32), exif, notes)


def exposure_ratio(near: Photo, far: Photo, default: float = 1.0) -> tuple[float, str]:
    """Exposure of the near shot over the far shot, and where the number came from."""
    en, ef = near.exposure, far.exposure
    if en is None or ef is None:
        return default, "configuration (capture.exposure_ratio; no complete EXIF exposure)"
    return en / ef, "EXIF (exposure time x ISO / f-number^2)"
