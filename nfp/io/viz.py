"""Pictures for people: labelled contact sheets of images and maps."""

from __future__ import annotations

import cv2
import numpy as np
import torch
from torch import Tensor

Tile = tuple[str, np.ndarray]


def display(x: Tensor | np.ndarray) -> np.ndarray:
    """A displayable float ``(H, W, 3)`` image in [0, 1] from ``(C, H, W)`` or ``(1, C, H, W)``."""
    if isinstance(x, Tensor):
        x = x.detach().float().cpu()
        if x.dim() == 4:
            x = x[0]
        x = x.permute(1, 2, 0).numpy()
    x = np.asarray(x, dtype=np.float32)
    if x.ndim == 2:
        x = x[..., None]
    if x.shape[2] == 1:
        x = np.repeat(x, 3, axis=2)
    return np.clip(x, 0, 1)


def robust_normalize(x: Tensor, lo_pct: float = 1.0, hi_pct: float = 99.0) -> Tensor:
    """Stretch ``x`` so that its ``lo_pct``..``hi_pct`` percentiles span [0, 1]."""
    flat = x.detach().flatten().float()
    lo, hi = torch.quantile(flat, lo_pct / 100), torch.quantile(flat, hi_pct / 100)
    return ((x - lo) / (hi - lo).clamp_min(1e-12)).clamp(0, 1)


def contact_sheet(rows: list[list[Tile]], tile: int = 256, label_height: int = 22) -> np.ndarray:
    """A grid of labelled tiles as an RGB float image in [0, 1].

    Args:
        rows: rows of (label, image) pairs; images are ``(H, W, 3)`` floats in [0, 1]
            (see :func:`display`), resized to ``tile`` pixels wide.
        tile: tile width in pixels.
    """
    cols = max(len(r) for r in rows)
    cell_h = tile + label_height
    sheet = np.full((cell_h * len(rows), tile * cols, 3), 30, np.uint8)
    for i, row in enumerate(rows):
        for j, (label, img) in enumerate(row):
            img = display(img)
            h = min(tile, max(1, round(img.shape[0] * tile / img.shape[1])))
            img = cv2.resize(img, (tile, h), interpolation=cv2.INTER_AREA)
            y0, x0 = i * cell_h, j * tile
            sheet[y0 + label_height : y0 + label_height + h, x0 : x0 + tile] = np.round(
                img * 255
            ).astype(np.uint8)
            # OpenCV draws text on 8-bit images only.
            cv2.putText(sheet, label, (x0 + 4, y0 + label_height - 6), cv2.FONT_HERSHEY_SIMPLEX,
                        0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return sheet.astype(np.float32) / 255
