"""Capture quality checks: warnings a practitioner can act on before trusting the maps.

Each check returns a :class:`Check` with a level: ``ok``, ``warn`` (the maps are made,
the report says what to improve) or ``error`` (the result would be meaningless: the
run stops and the message says what to re-shoot). Thresholds are the ``quality``
config section, whose schema is :class:`QualityConfig` (``quality.NAME=VALUE``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np
from omegaconf import DictConfig, OmegaConf

from nfp.errors import ConfigError, InputError

LEVELS = ("ok", "warn", "error")


@dataclass
class Check:
    """One quality check: its name, level, measured value, threshold and advice."""

    name: str
    level: str
    value: float | None
    threshold: float | None
    message: str

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class QualityConfig:
    """Thresholds (fractions of pixels, encoded levels in [0, 1], pixels)."""

    saturated_warn: float = 0.02  # fraction of clipped pixels that earns a warning
    saturated_error: float = 0.6  # ... that makes the photo unusable
    clip_level: float = 0.98  # linear value counted as clipped
    dark_warn: float = 0.04  # median encoded level of the far photo below this: low SNR
    dark_error: float = 0.004  # 99th-percentile encoded level below this: a black photo
    highlight_offset: float = 0.25  # flash highlight farther than this from the centre
    kl_tolerance: float = 2.0  # measured K_L off the expected one by more than this factor
    height_tolerance: float = 1.3  # a measured shot height off the model's by more than this
    blur_warn: float = 0.05  # sharpness (Laplacian over gradient energy, ~1/blur px at 512 px)
    min_inliers: int = 20  # registration inliers below this
    similarity_error: float = 0.15  # structure correlation of the registered pair below this
    swap_error: float | None = 0.3  # near/far fall-off contrast below this share of the
    # expected one: swapped or identical photos (null: not checked)
    min_side: int = 64  # a photo's short side below this (px) is an error
    gamma: float = 2.2  # display encoding used for the level checks


def _encoded(linear: np.ndarray, gamma: float) -> np.ndarray:
    return np.clip(linear, 0, 1) ** (1.0 / gamma)


def _gray(linear: np.ndarray, gamma: float, size: int = 512) -> np.ndarray:
    """Encoded luminance ``(h, w)`` at most ``size`` pixels on the long side."""
    g = _encoded(linear, gamma) @ np.array([0.299, 0.587, 0.114], np.float32)
    scale = size / max(g.shape)
    if scale < 1:
        g = cv2.resize(g, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    return g.astype(np.float32)


def saturation(name: str, linear: np.ndarray, q: QualityConfig) -> Check:
    frac = float((linear.max(axis=2) >= q.clip_level).mean())
    if frac >= q.saturated_error:
        return Check(f"saturated_{name}", "error", frac, q.saturated_error,
                     f"{frac:.0%} of the {name} photo is over-exposed: re-shoot it with a "
                     "shorter exposure or lower ISO (the flash highlight must not burn out)")
    level = "warn" if frac >= q.saturated_warn else "ok"
    msg = (f"{frac:.1%} of the {name} photo is over-exposed; those pixels carry no "
           "reflectance (a shorter exposure helps)") if level == "warn" else "ok"
    return Check(f"saturated_{name}", level, frac, q.saturated_warn, msg)


def darkness(name: str, linear: np.ndarray, q: QualityConfig) -> Check:
    enc = _encoded(linear, q.gamma)
    top, median = float(np.percentile(enc, 99)), float(np.median(enc))
    if top < q.dark_error:
        return Check(f"dark_{name}", "error", top, q.dark_error,
                     f"the {name} photo is black: re-shoot it with the flash on and a "
                     "longer exposure")
    if name == "far" and median < q.dark_warn:
        return Check(f"dark_{name}", "warn", median, q.dark_warn,
                     f"the far photo is dark (median level {median:.3f}): low SNR; raise "
                     "the exposure or ISO of the far shot (and record it in EXIF)")
    return Check(f"dark_{name}", "ok", median, q.dark_warn, "ok")


def _smooth_ratio(near: np.ndarray, far: np.ndarray) -> np.ndarray:
    """Near over far linear luminance ``(h, w)``, at 128 px and smoothed, of a registered
    pair ``(H, W, 3)``: the albedo divides out, the two flashes' fall-offs remain."""
    def smooth(img: np.ndarray) -> np.ndarray:
        return cv2.GaussianBlur(_gray(img, 1.0, 128), (0, 0), 4) + 1e-4
    return smooth(near) / smooth(far)


def photo_size(name: str, linear: np.ndarray, q: QualityConfig) -> Check:
    """A photo too small to hold a material sample (and to register) is an error."""
    h, w = linear.shape[:2]
    if min(h, w) < q.min_side:
        return Check(f"size_{name}", "error", float(min(h, w)), float(q.min_side),
                     f"the {name} photo is only {w}x{h} px: a capture needs at least "
                     f"{q.min_side} px on its short side (quality.min_side)")
    return Check(f"size_{name}", "ok", float(min(h, w)), float(q.min_side), "ok")


def identical(near: np.ndarray, far: np.ndarray, q: QualityConfig) -> Check:
    """The same photo given twice (``quality.swap_error=null`` lets it through)."""
    if q.swap_error is not None and near.shape == far.shape and np.array_equal(near, far):
        return Check("identical_photos", "error", 1.0, None,
                     "the near and far photos are the same image: give the near-field and "
                     "the far-field shot (quality.swap_error=null to run anyway)")
    return Check("identical_photos", "ok", 0.0, None, "ok")


def near_far_order(near: np.ndarray, far: np.ndarray, h_near: float, h_far: float,
                   q: QualityConfig) -> Check:
    """Is the near photo the closer shot? On the registered pair ``(H, W, 3)`` the log
    of near / far drops from the centre (radius < 0.3 half-widths) to the rim (> 0.8) by
    about the flat sample's ``log((h_N / d_N^3) / (h_F / d_F^3))`` drop, since the
    closer flash falls off faster. The value is the measured drop over that expected
    one: about 1 (or more, with a specular highlight under the flash) for a good pair,
    0 for two identical shots, -1 for a swapped pair; below ``q.swap_error`` is an
    error."""
    if q.swap_error is None:
        return Check("near_far_order", "ok", None, None, "not checked (quality.swap_error=null)")
    log_ratio = np.log(_smooth_ratio(near, far))
    h, w = log_ratio.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    r2 = (2 * xs / (w - 1) - 1) ** 2 + (2 * ys / (h - 1) - 1) ** 2
    centre, rim = r2 < 0.3**2, r2 > 0.8**2

    def drop(values: np.ndarray) -> float:
        return float(values[centre].mean() - values[rim].mean())

    def falloff(height: float) -> np.ndarray:  # log of h / d^3 on the flat sample
        return np.log(height) - 1.5 * np.log(height**2 + r2)

    score = drop(log_ratio) / max(drop(falloff(h_near) - falloff(h_far)), 1e-9)
    if score < q.swap_error:
        return Check("near_far_order", "error", score, q.swap_error,
                     f"the near photo does not fall off like the closer shot (near/far "
                     f"fall-off {score:.2f} of the expected, -1 means swapped, 0 identical): "
                     "were near and far swapped? (quality.swap_error=null to run anyway)")
    return Check("near_far_order", "ok", score, q.swap_error, "ok")


def highlight_offset(near: np.ndarray, far: np.ndarray, q: QualityConfig) -> Check:
    """Distance of the flash's peak from the image centre, in half-sizes, on the
    registered pair ``(H, W, 3)``: the near/far ratio divides the albedo out, leaving the
    near shot's fall-off, whose peak sits under the flash."""
    ratio = _smooth_ratio(near, far)
    y, x = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    h, w = ratio.shape
    off = math.hypot((x - (w - 1) / 2) / (w / 2), (y - (h - 1) / 2) / (h / 2))
    if off > q.highlight_offset:
        return Check("highlight_centre", "warn", off, q.highlight_offset,
                     f"the flash highlight is {off:.2f} half-widths from the centre of the "
                     "near photo: hold the phone straight above the sample's centre")
    return Check("highlight_centre", "ok", off, q.highlight_offset, "ok")


def kl_consistency(measured: float, expected: float, q: QualityConfig) -> Check:
    """K_L measured on the pair against (h_F/h_N)^2 times the exposure ratio (``ok``,
    not measured, when ``measured`` is NaN: the near photo's centre is saturated)."""
    if math.isnan(measured):
        return Check("kl", "ok", measured, expected, "not measured: the near photo is "
                     "saturated around its centre")
    factor = max(measured, 1e-12) / expected
    off = max(factor, 1 / factor)
    if off > q.kl_tolerance:
        return Check("kl", "warn", measured, expected,
                     f"the measured near/far brightness ratio K_L={measured:.2f} is {off:.1f}x "
                     f"off the expected {expected:.2f}: check the capture distances "
                     "(capture.near / capture.far) and the exposure ratio")
    return Check("kl", "ok", measured, expected, "ok")


def shot_heights(measured: tuple[float, float] | None, trained: tuple[float, float],
                 q: QualityConfig) -> Check:
    """Each shot's measured height (``nfp.capture.heights``; ``None``: not measured)
    against the one the model was trained for: a warning beyond ``q.height_tolerance``.
    The far photo is scaled to the model's far height, but a highlight covers another
    share of the sample from elsewhere, and the network has not seen that."""
    if measured is None:
        return Check("shot_heights", "ok", None, q.height_tolerance,
                     "not measured (infer.heights, EXIF focal lengths)")
    worst = ""
    factor = 1.0
    for name, got, want in zip(("near", "far"), measured, trained, strict=True):
        off = max(got / want, want / got)
        if off > factor:
            factor = off
            worst = (f"the {name} shot was taken from {got:.2f} half sides of the sample, the "
                     f"model's from {want:g} ({off:.2f}x): hold the phone "
                     f"{'higher' if got < want else 'lower'} for it (task=plan says where)")
    if factor > q.height_tolerance:
        return Check("shot_heights", "warn", factor, q.height_tolerance, worst)
    return Check("shot_heights", "ok", factor, q.height_tolerance, "ok")


def sharpness(name: str, linear: np.ndarray, q: QualityConfig) -> Check:
    """Laplacian energy over gradient energy: scale-free, low for blurred photos."""
    g = _gray(linear, q.gamma)
    lap = cv2.Laplacian(g, cv2.CV_32F)
    gx, gy = cv2.Sobel(g, cv2.CV_32F, 1, 0), cv2.Sobel(g, cv2.CV_32F, 0, 1)
    value = float(np.sqrt((lap**2).mean() / max(float((gx**2 + gy**2).mean()), 1e-12)))
    if value < q.blur_warn:
        return Check(f"blur_{name}", "warn", value, q.blur_warn,
                     f"the {name} photo looks blurred: hold the phone still or brace it")
    return Check(f"blur_{name}", "ok", value, q.blur_warn, "ok")


def registration_inliers(inliers: int, q: QualityConfig) -> Check:
    if inliers < q.min_inliers:
        return Check("registration_inliers", "warn", inliers, q.min_inliers,
                     f"registration used only {inliers} correspondences: check the overlay "
                     "image (more texture in view, or markers around the sample, help)")
    return Check("registration_inliers", "ok", inliers, q.min_inliers, "ok")


def similarity(near: np.ndarray, far_registered: np.ndarray, valid: np.ndarray,
               q: QualityConfig) -> Check:
    """How much structure the registered pair ``(H, W, 3)`` shares: the same material
    shares it under any lighting, different materials do not.

    Two correlations over ``valid``, the larger counts: of the band-passed log luminance,
    its sign ignored, and of its gradient magnitude. Relief lit from the side in the near
    shot and from the front in the far one can invert the first (simulated bumpy metals:
    -0.22); the edges stay where they are.
    """
    def log_gray(img: np.ndarray) -> np.ndarray:
        return np.log(_gray(img, 1.0) + 1e-3)  # log: lighting becomes an additive trend

    def band(img: np.ndarray) -> np.ndarray:
        g = log_gray(img)
        return cv2.GaussianBlur(g, (0, 0), 1.0) - cv2.GaussianBlur(g, (0, 0), 8.0)

    def edges(img: np.ndarray) -> np.ndarray:
        g = cv2.GaussianBlur(log_gray(img), (0, 0), 1.0)
        mag = np.hypot(cv2.Sobel(g, cv2.CV_32F, 1, 0), cv2.Sobel(g, cv2.CV_32F, 0, 1))
        return mag - cv2.GaussianBlur(mag, (0, 0), 8.0)

    a = band(near)
    m = cv2.resize(valid.astype(np.float32), a.shape[::-1], interpolation=cv2.INTER_AREA) > 0.99
    if m.sum() < 100:
        return Check("same_material", "error", 0.0, q.similarity_error,
                     "the registered far photo hardly overlaps the near photo")

    def corr(x: np.ndarray, y: np.ndarray) -> float:
        x, y = x[m] - x[m].mean(), y[m] - y[m].mean()
        return float((x * y).sum() / max(math.sqrt(float((x**2).sum() * (y**2).sum())), 1e-12))

    score = max(abs(corr(a, band(far_registered))), corr(edges(near), edges(far_registered)))
    if score < q.similarity_error:
        return Check("same_material", "error", score, q.similarity_error,
                     f"the near and far photos do not seem to show the same material "
                     f"(structure correlation {score:.2f} after registration): re-shoot the pair")
    return Check("same_material", "ok", score, q.similarity_error, "ok")


def raise_on_errors(checks: list[Check], context: str) -> None:
    """Stop with one line per failed check (what to re-shoot)."""
    errors = [c for c in checks if c.level == "error"]
    if errors:
        raise InputError(context, "; ".join(c.message for c in errors))


def summary(checks: list[Check]) -> str:
    """``"3 ok, 1 warning"``-style summary."""
    warn = sum(c.level == "warn" for c in checks)
    return f"{len(checks) - warn} ok, {warn} warning{'s' * (warn != 1)}"


def quality_config(cfg: DictConfig) -> QualityConfig:
    """The ``quality`` thresholds (gamma defaults to the capture's)."""
    known = QualityConfig.__dataclass_fields__
    given = {"gamma": float(cfg.capture.gamma),
             **(OmegaConf.to_container(cfg.quality, resolve=True) or {})}
    unknown = sorted(set(given) - set(known))
    if unknown:
        raise ConfigError(f"unknown quality options {unknown}; known: {', '.join(known)}")
    return QualityConfig(**given)
