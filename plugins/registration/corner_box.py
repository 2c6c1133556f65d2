"""The corners of a square frame around the sample (the paper's fallback).

Setup and assumptions:

- the sample lies inside a square frame (a border of card or tape) of one uniform
  colour, darker (``frame: dark``) or lighter (``frame: light``) than the sample along
  its edges and than the ground around it: choose the one that contrasts;
- the far photo shows the whole frame, around its centre. The quad is the frame's
  INNER edge, where the sample begins. Thresholds from dark to bright are tried, and the
  darkest ring of frame-coloured pixels around the centre (found by contours) is the
  frame; its inside, made convex (dark bits of the sample touching the frame cannot bite
  into it), is reduced to 4 corners by ``cv2.approxPolyDP``;
- the near photo is the material area: it shows the sample and at most the frame's band
  at its edges, no ground. Each side of its quad is the frame band's inner edge where a
  band runs along that image edge, else the image edge itself (the outline
  (-0.5, -0.5) to (w - 0.5, h - 0.5));
- the photos are rotated by less than 45 deg relative to each other: a square frame has
  no orientation of its own, the corners are ordered TL, TR, BR, BL by their direction
  from the centre.

Every side is then located to sub-pixel precision by intensity profiles across it (the
steepest step, in linear values, where the profile leaves the frame colour) and a robust
line fit; the corners are the intersections of adjacent sides. (``cv2.cornerSubPix`` on
the corners themselves would be pulled by the sample's texture next to them.) A side
whose profiles mostly disagree is an error, not a guess. ``H`` is the exact 4-point
``cv2.getPerspectiveTransform`` of the far quad onto the near quad, so ``inliers`` is 4
and ``rmse_px`` 0.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from nfp.capture.registration import (
    Registration,
    RegistrationError,
    check_homography,
    downscale,
    luminance,
    outline,
)
from nfp.errors import ConfigError
from nfp.registry import register

_STEP = 0.5  # px between the samples of an edge profile
_RAYS = 48  # profiles per side
_AGREE_PX = 1.5  # a profile's edge within this of the side's line agrees with it
_MIN_AGREE = 0.5  # share of a side's profiles that must agree
_SIDES = ("top", "right", "bottom", "left")  # from corner i to corner i + 1 (TL, TR, ...)


def _profiles(gray: np.ndarray, starts: np.ndarray, direction: np.ndarray,
              length: float) -> np.ndarray:
    """Bilinear samples ``(K, L, 2)`` of ``gray`` ``(H, W, 2)`` along rays from ``starts``
    ``(K, 2)``."""
    t = np.arange(0, length, _STEP, dtype=np.float32)
    pts = starts[:, None, :] + t[None, :, None] * direction.astype(np.float32)
    return cv2.remap(gray, pts[..., 0].astype(np.float32), pts[..., 1].astype(np.float32),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def _edge_offsets(prof: np.ndarray, level: float) -> np.ndarray:
    """Offset (px) along each profile ``(K, L, 2)`` of the step out of the frame (dark:
    encoded value ``<= level``) into the sample: the steepest rise of the linear value
    near the first exit after being in the frame; NaN where a profile never leaves it."""
    inside = prof[..., 0] <= level
    entered = np.maximum.accumulate(inside, axis=1)
    exits = entered & ~inside
    out = np.full(len(prof), np.nan)
    grad = np.diff(prof[..., 1], axis=1)
    for k in np.flatnonzero(exits.any(axis=1)):
        i = int(np.argmax(exits[k]))
        lo, hi = max(0, i - 5), min(grad.shape[1], i + 4)
        j = lo + int(np.argmax(grad[k, lo:hi]))
        if 0 < j < grad.shape[1] - 1:  # parabola through the peak and its neighbours
            a, b, c = grad[k, j - 1:j + 2]
            den = a - 2 * b + c
            j += 0.5 * (a - c) / den if den < 0 else 0.0
        out[k] = (j + 0.5) * _STEP  # grad[j] sits between samples j and j + 1
    return out


def _line(points: np.ndarray) -> tuple[np.ndarray, int]:
    """Homogeneous line ``(3,)`` through ``(N, 2)`` points, robustly: a Huber fit, then
    twice a least-squares fit to the points within 3 robust sigmas (at least 1 px), so
    that profiles which met the sample's own edges first drop out; and the number of
    points within ``_AGREE_PX`` of it."""
    pts = points.astype(np.float32)
    vx, vy, x0, y0 = cv2.fitLine(pts, cv2.DIST_HUBER, 0, 0.01, 0.01).ravel()
    for _ in range(2):
        r = np.abs((pts[:, 0] - x0) * vy - (pts[:, 1] - y0) * vx)
        keep = r <= max(1.0, 3 * 1.4826 * float(np.median(r)))
        if keep.sum() < 2:
            break
        vx, vy, x0, y0 = cv2.fitLine(pts[keep], cv2.DIST_L2, 0, 0.01, 0.01).ravel()
    r = np.abs((pts[:, 0] - x0) * vy - (pts[:, 1] - y0) * vx)
    return np.cross([x0, y0, 1.0], [x0 + vx, y0 + vy, 1.0]), int((r <= _AGREE_PX).sum())


def _side(photo: str, side: str, base: np.ndarray, normal: np.ndarray,
          offsets: np.ndarray) -> np.ndarray:
    """The line of a side from its profiles' edge offsets; an error unless most agree."""
    ok = np.isfinite(offsets)
    line, agree = _line(base[ok] + offsets[ok, None] * normal) if ok.sum() >= 2 else (None, 0)
    if line is None or agree < _MIN_AGREE * len(base):
        raise RegistrationError("corner_box", f"{photo} photo: the {side} side of the frame is "
                                f"not a straight edge (only {agree} of {len(base)} profiles "
                                "agree): does the frame contrast with the sample all along?")
    return line


def _corners(lines: list[np.ndarray]) -> np.ndarray:
    """The ``(4, 2)`` intersections of consecutive lines (side i meets side i + 1)."""
    pts = [np.cross(lines[i - 1], lines[i]) for i in range(4)]
    return np.array([p[:2] / p[2] for p in pts])


def order_corners(quad: np.ndarray) -> np.ndarray:
    """``(4, 2)`` corners ordered TL, TR, BR, BL by their direction from the centre."""
    d = quad - quad.mean(0)
    ang = np.arctan2(d[:, 1], d[:, 0])
    order = np.argsort(ang)  # clockwise on screen (y down), from the left
    first = int(np.argmin(np.abs(np.angle(np.exp(1j * (ang[order] + 0.75 * math.pi))))))
    return quad[np.roll(order, -first)]


@register("registration", "corner_box")
class CornerBoxRegistration:
    """Args:
        frame: ``dark`` or ``light``: the frame's colour against sample and ground.
        max_side: long side (px) of the images the coarse detection sees.
        band: widest frame band (share of the near photo's side) searched for at the
            near photo's edges.
    """

    def __init__(self, frame: str = "dark", max_side: int = 1024, band: float = 0.25) -> None:
        if frame not in ("dark", "light"):
            raise ConfigError(f"registration=corner_box: frame must be dark or light, got {frame}")
        self.frame, self.max_side, self.band = frame, max_side, band

    def _grey_level(self, v: float) -> float:
        """An encoded value of :meth:`_gray` as a grey level, and back (an involution)."""
        return 255.0 - v if self.frame == "light" else v

    def _gray(self, img: np.ndarray) -> np.ndarray:
        """``(H, W, 2)`` float32, lightly smoothed, the frame dark: the gamma-encoded grey
        level (for thresholds: perceptually even steps) and the linear luminance x 255
        (for locating edges: a blurred step keeps its steepest point on the edge in
        linear values; gamma encoding moves it about 0.3 px towards the darker side)."""
        lin = 255.0 * luminance(img)
        both = np.stack([255.0 * (lin / 255.0) ** (1 / 2.2), lin], axis=-1)
        both = 255.0 - both if self.frame == "light" else both
        return cv2.GaussianBlur(both.astype(np.float32), (0, 0), 1.0)

    def _ring_quad(self, small: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The inner quad ``(4, 2)`` of a frame-coloured (``<= level``) ring around the
        centre of ``small``, and the ``(H, W)`` mask of its inside; ``None`` if none."""
        mask = cv2.morphologyEx((small <= level).astype(np.uint8), cv2.MORPH_OPEN,
                                np.ones((3, 3), np.uint8))
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        h, w = small.shape
        centre = ((w - 1) / 2, (h - 1) / 2)
        around = [c for c in contours if cv2.pointPolygonTest(c, centre, False) > 0]
        if not around:
            return None
        filled = np.zeros_like(mask)
        cv2.drawContours(filled, [max(around, key=cv2.contourArea)], -1, 1, cv2.FILLED)
        inside = (filled > 0) & (mask == 0)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(inside.astype(np.uint8), 4)
        big = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= 0.002 * filled.sum()]
        if not big or inside.sum() < 0.3 * filled.sum():
            return None
        inside = np.isin(labels, big)
        hull = cv2.convexHull(np.column_stack(np.nonzero(inside))[:, ::-1].astype(np.int32))
        for eps in np.linspace(0.005, 0.1, 20):
            approx = cv2.approxPolyDP(hull, eps * cv2.arcLength(hull, True), True)
            if len(approx) == 4:
                quad = approx.reshape(4, 2).astype(np.float64)
                # Mostly sample inside, else the ring is something the sample drew.
                solid = inside.sum() >= 0.5 * cv2.contourArea(quad.astype(np.float32))
                return (quad, inside) if solid else None
        return None

    def _far_quad(self, gray: np.ndarray) -> tuple[np.ndarray, float, float]:
        """The frame's inner edge in the far photo ``(4, 2)``, and the frame's and the
        sample's median levels (values of :meth:`_gray`).

        Thresholds from dark to the median are tried; the frame is the darkest ring
        (whatever rings the sample's darker parts or the ground close come later). It is
        cut again at a quarter of the way from the frame's level to the sample's median,
        well above the frame's noise and below most of the sample.
        """
        small, scale = downscale(np.ascontiguousarray(gray[..., 0]), self.max_side)
        # The darkest ring around the centre is the frame: the first threshold that
        # closes one, if the next closes it too (a single one may be noise).
        previous = None
        for t in np.unique(np.percentile(small, np.arange(1.0, 51.0, 2.0))):
            ring = self._ring_quad(small, float(t))
            if ring is not None and previous is not None:
                break
            previous = ring
        else:
            raise RegistrationError("corner_box", f"far photo: no {self.frame} frame around a "
                                    "lighter sample near the centre (is the whole frame in the "
                                    "picture, and darker than sample and ground?)")
        inside = previous[1]
        sample_level = float(np.median(small[inside]))
        grown = [cv2.dilate(inside.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
                 for k in (7, 21)]
        frame_level = float(np.median(small[grown[1] & ~grown[0]]))  # a band just outside
        # Cut again, and locate the sides, where the grey level first leaves the
        # (uniform) frame colour: above the frame's noise, below the sample's darker parts.
        exit_level = frame_level + 0.25 * (sample_level - frame_level)
        ring = self._ring_quad(small, exit_level)
        if ring is None:
            raise RegistrationError("corner_box", "far photo: the frame does not separate from "
                                    f"the sample (grey levels {frame_level:.0f} vs "
                                    f"{sample_level:.0f})")
        quad = order_corners(cv2.perspectiveTransform(ring[0][None], np.linalg.inv(scale))[0])
        return self._refine_far(gray, quad, exit_level), frame_level, sample_level

    def _refine_far(self, gray: np.ndarray, quad: np.ndarray, level: float) -> np.ndarray:
        """Sub-pixel sides through the steepest frame -> sample step across each side."""
        centre = quad.mean(0)
        lines = []
        for name, a, b in zip(_SIDES, quad, np.roll(quad, -1, axis=0), strict=True):
            side = b - a
            span = float(np.linalg.norm(side))
            normal = np.array([-side[1], side[0]]) / span
            normal = normal if normal @ (centre - a) > 0 else -normal  # into the sample
            reach = max(8.0, 0.04 * span)
            base = a + np.linspace(0.1, 0.9, _RAYS)[:, None] * side - reach * normal
            off = _edge_offsets(_profiles(gray, base, normal, 2 * reach), level)
            lines.append(_side("far", name, base, normal, off))
        return _corners(lines)

    def _near_quad(self, gray: np.ndarray, frame_ratio: float) -> tuple[np.ndarray, list[bool]]:
        """The near quad ``(4, 2)`` and, per side (top, right, bottom, left), whether the
        frame band was seen there (else the side is the image edge).

        A side shows the frame when the grey level along it, relative to the sample's
        (the photo's median, as in the far photo), is on the frame's side of the
        geometric mean of 1 and the far photo's frame / sample ratio ``frame_ratio``:
        ratios, so that the exposures cancel.
        """
        h, w = gray.shape[:2]
        f = self._grey_level
        sample = float(np.median(gray[..., 0]))
        rim = outline(gray.shape)
        lines, seen = [], []
        inward = ([0, 1], [-1, 0], [0, -1], [1, 0])
        for i, (name, normal) in enumerate(zip(_SIDES, np.array(inward, float), strict=True)):
            a, b = rim[i], rim[(i + 1) % 4]
            depth = self.band * (h if normal[1] else w)
            base = a + np.linspace(0.1, 0.9, _RAYS)[:, None] * (b - a) + 0.5 * normal
            prof = _profiles(gray, base, normal, depth)
            border = float(np.median(prof[:, 0, 0]))
            ratio = max(f(border) / max(f(sample), 1.0), 1e-3)
            seen.append(abs(math.log(ratio / frame_ratio)) < abs(math.log(ratio)))
            if seen[-1]:
                off = _edge_offsets(prof, border + 0.25 * (sample - border))
                lines.append(_side("near", name, base, normal, off))
            else:
                lines.append(np.cross([*a, 1.0], [*b, 1.0]))
        return _corners(lines), seen

    def __call__(self, near: np.ndarray, far: np.ndarray) -> Registration:
        far_quad, frame_level, sample_level = self._far_quad(self._gray(far))
        f = self._grey_level
        near_quad, seen = self._near_quad(self._gray(near),
                                          f(frame_level) / max(f(sample_level), 1.0))
        H = cv2.getPerspectiveTransform(far_quad.astype(np.float32), near_quad.astype(np.float32))
        H = check_homography(H.astype(np.float64), near.shape, far.shape, "corner_box")
        return Registration(H, "corner_box", 4, 0.0, {
            "far_quad": far_quad.round(3).tolist(), "near_quad": near_quad.round(3).tolist(),
            "near_frame_sides": [s for s, v in zip(_SIDES, seen, strict=True) if v]})
