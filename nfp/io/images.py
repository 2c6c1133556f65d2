"""Reading and writing images as float32 ``(H, W, C)`` arrays in RGB order.

Values are returned as stored (8-bit / 255, 16-bit / 65535, EXR floats as is), never
gamma-decoded: whether a file holds sRGB or linear data is the caller's decision.
Writes are atomic (temp file in the destination folder, then ``os.replace``), so an
interrupted run never leaves a half-written image behind.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np
import OpenEXR
import torch

from nfp.errors import InputError

CV2_EXTENSIONS: tuple[str, ...] = (".png", ".jpg", ".jpeg", ".tif", ".tiff")
IMAGE_EXTENSIONS: tuple[str, ...] = (*CV2_EXTENSIONS, ".exr")
# Every complete PNG ends with an empty IEND chunk: length 0, type, CRC.
_PNG_TRAILER = b"\x00\x00\x00\x00IEND\xaeB`\x82"
_UNREADABLE = "not a readable image (truncated or unsupported format)"
# Channel names per channel count; read_image accepts any single channel name.
_EXR_NAMES: dict[int, tuple[str, ...]] = {1: ("Y",), 3: ("R", "G", "B"), 4: ("R", "G", "B", "A")}


# ---- helpers -----------------------------------------------------------------------
@contextmanager
def _quiet_cv2() -> Iterator[None]:
    """Silence OpenCV's own log output (decode/write warnings) for the block only."""
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        yield
    finally:
        cv2.utils.logging.setLogLevel(level)


def to_numpy_image(x: np.ndarray | torch.Tensor) -> np.ndarray:
    """A float32 ``(H, W, C)`` array from an image array or tensor.

    Args:
        x: numpy ``(H, W)`` or ``(H, W, C)``, or a tensor ``(H, W)``, ``(C, H, W)`` or
            ``(1, C, H, W)`` (tensors are channel-first, as everywhere in torch code).
    """
    if isinstance(x, torch.Tensor):
        t = x.detach().to("cpu", torch.float32)
        if t.dim() == 4 and t.shape[0] == 1:
            t = t[0]
        if t.dim() == 3:
            t = t.permute(1, 2, 0)
        elif t.dim() != 2:
            raise ValueError(f"expected a (C, H, W) or (1, C, H, W) tensor, got {tuple(x.shape)}")
        a = t.numpy()
    else:
        a = np.asarray(x, dtype=np.float32)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3:
        raise ValueError(f"expected an (H, W) or (H, W, C) array, got shape {a.shape}")
    return np.ascontiguousarray(a, dtype=np.float32)


def _writable(array: np.ndarray | torch.Tensor) -> np.ndarray:
    """``to_numpy_image`` plus the checks shared by the writers: 1, 3 or 4 finite channels."""
    a = to_numpy_image(array)
    if a.shape[2] not in (1, 3, 4):
        raise ValueError(f"can only write 1, 3 or 4 channels, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"image has {int((~np.isfinite(a)).sum())} NaN/inf values")
    return a


# ---- reading -----------------------------------------------------------------------
def read_image(path: str | Path) -> np.ndarray:
    """Read a PNG, JPEG, TIFF or EXR file as float32 ``(H, W, C)``, C = 1, 3 or 4, RGB(A).

    Integer images are scaled to [0, 1] by their type's maximum; float data is returned
    as stored. EXR files need R, G, B (and optionally A) channels or a single channel of
    any name.

    Raises:
        InputError: naming the file and the problem (missing, truncated, unsupported
            extension, NaN/inf values, ...).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found")
    ext = path.suffix.lower()
    if ext not in IMAGE_EXTENSIONS:
        raise InputError(path, f"unsupported file extension '{path.suffix}' "
                         f"(expected one of {', '.join(IMAGE_EXTENSIONS)})")
    image = _read_exr(path) if ext == ".exr" else _read_cv2(path)
    bad = int((~np.isfinite(image)).sum())
    if bad:
        raise InputError(path, f"contains {bad} NaN/inf values")
    return image


def _read_cv2(path: Path) -> np.ndarray:
    try:
        data = path.read_bytes()
    except OSError as e:
        raise InputError(path, f"cannot be read ({e.strerror})") from None
    if not data:  # imdecode asserts on an empty buffer
        raise InputError(path, "is empty (0 bytes)")
    # libpng decodes a cut-off file partially or prints errors; refuse it up front.
    if path.suffix.lower() == ".png" and not data.endswith(_PNG_TRAILER):
        raise InputError(path, _UNREADABLE)
    # imdecode on the bytes read above (rather than imread) reads the file only once.
    with _quiet_cv2():
        try:
            raw = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        except cv2.error:  # some decoders assert instead of returning None
            raw = None
    if raw is None:
        raise InputError(path, _UNREADABLE)
    if raw.ndim == 2:
        raw = raw[:, :, None]
    if raw.shape[2] == 3:
        raw = cv2.cvtColor(raw, cv2.COLOR_BGR2RGB)
    elif raw.shape[2] == 4:
        raw = cv2.cvtColor(raw, cv2.COLOR_BGRA2RGBA)
    if np.issubdtype(raw.dtype, np.integer):
        return raw.astype(np.float32) / np.float32(np.iinfo(raw.dtype).max)
    return raw.astype(np.float32)


def _read_exr(path: Path) -> np.ndarray:
    if path.stat().st_size == 0:
        raise InputError(path, "is empty (0 bytes)")
    try:
        channels = OpenEXR.File(str(path), separate_channels=True).channels()
        planes = {name: ch.pixels for name, ch in channels.items()}
    except (RuntimeError, ValueError, OSError):  # a cut-off file: "Invalid part index '0'"
        raise InputError(path, _UNREADABLE) from None
    if {"R", "G", "B"} <= planes.keys():
        names = _EXR_NAMES[4] if "A" in planes else _EXR_NAMES[3]
    elif len(planes) == 1:
        names = tuple(planes)
    else:
        raise InputError(path, f"unsupported EXR channels {sorted(planes)} "
                         "(expected R, G, B[, A] or a single channel)")
    return np.stack([planes[n] for n in names], axis=-1).astype(np.float32)


# ---- writing -----------------------------------------------------------------------
@contextmanager
def atomic_write(path: str | Path) -> Iterator[Path]:
    """Yield a temp path next to ``path`` to write to; on success it replaces ``path``.

    The temp name keeps ``path``'s extension (so format-by-extension writers such as
    ``cv2.imwrite`` work) and lives in the same folder (so ``os.replace`` is atomic). On
    an exception the temp file is removed and ``path`` is left untouched. The parent
    folder is created if needed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # A fresh name rather than mkstemp: the writer creates the file with normal
    # permissions, where mkstemp's 0600 would survive the rename.
    tmp = path.with_name(f".{path.stem}.{uuid.uuid4().hex[:12]}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_png(path: str | Path, array: np.ndarray | torch.Tensor, bits: int = 16) -> Path:
    """Write values in [0, 1] (clipped, rounded to nearest) as an 8- or 16-bit PNG.

    Args:
        array: ``(H, W)``, ``(H, W, 1|3|4)`` array (RGB order) or a channel-first tensor
            (see :func:`to_numpy_image`).
        bits: 8 or 16.

    Returns:
        ``path`` as a ``Path``.
    """
    if bits not in (8, 16):
        raise ValueError(f"bits must be 8 or 16, got {bits}")
    a = _writable(array)
    top = 2**bits - 1
    q = np.rint(np.clip(a, 0, 1) * top).astype(np.uint8 if bits == 8 else np.uint16)
    if q.shape[2] == 3:
        q = cv2.cvtColor(q, cv2.COLOR_RGB2BGR)
    elif q.shape[2] == 4:
        q = cv2.cvtColor(q, cv2.COLOR_RGBA2BGRA)
    path = Path(path)
    with atomic_write(path) as tmp, _quiet_cv2():
        if not cv2.imwrite(str(tmp), q):
            raise InputError(path, "cannot be written")
    return path


def write_exr(path: str | Path, array: np.ndarray | torch.Tensor) -> Path:
    """Write a float32 EXR with lossless ZIP compression: Y, R G B or R G B A channels.

    Args:
        array: ``(H, W)``, ``(H, W, 1|3|4)`` array or a channel-first tensor.

    Returns:
        ``path`` as a ``Path``.
    """
    a = _writable(array)
    names = _EXR_NAMES[a.shape[2]]
    channels = {n: np.ascontiguousarray(a[:, :, i]) for i, n in enumerate(names)}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    path = Path(path)
    with atomic_write(path) as tmp:
        try:
            OpenEXR.File(header, channels).write(str(tmp))
        except RuntimeError as e:
            raise InputError(path, f"cannot be written ({e})") from None
    return path
