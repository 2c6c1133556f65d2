"""Relation extraction between the near- and far-field captures (CONVENTIONS section 4).

The shared machinery lives here: flat-normal cosines, the intensity scale K_L, the
over-exposure mask and the :class:`RelationExtractor` base class. The variants
(``paper``, ``reference``, ``exact``, ``none``) are plugins in ``plugins/relation/``
that only define how the relation map itself is formed.

Every extractor takes clipped *linear* captures ``(B, 3, H, W)`` in [0, 1] (zeros and
saturated pixels allowed) and returns finite tensors only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from nfp.errors import ConfigError, InputError, check_choice
from nfp.physics.render import grid_coords

KL_MODES = ("nominal", "centre", "auto")
# Which images the over-exposure mask M_R looks at: the (denoised) pair the relation map is
# formed from, or the undenoised captures. A denoiser can brighten pixels past the
# threshold: with the session-12 default's, M_R covers 63 % of a matte constant sample
# (d 0.3, r 0.3, s 0.04), against 14 % of the raw captures.
MASK_SOURCES = ("denoised", "raw")
# Which near height the geometry (K_theta, cos_N |cos_N - cos_F|) uses: the configured h_N,
# or the one the measured K_L implies with h_F as configured. A hand-held near shot's height
# is off by N(0, 1) at h_N = 2.414 (CONVENTIONS section 5); K_L = (z_F / z_N)^2 is measured
# within 6 % on unclipped centres with z offsets alone, while x, y offsets can move a
# highlight into the K_L window (hence ``height_range``; ``benchmarks/height_cue.py``).
HEIGHT_MODES = ("nominal", "kl")
# Below this a (mean) far-image value is treated as black when forming K_L.
DARK_FLOOR = 1e-5


def log_flatten(x: Tensor) -> Tensor:
    """The release's dynamic-range flattening lf(x) = ln((x + 0.01) / 0.01) / ln(1.01 / 0.01).

    Maps [0, 1] onto [0, 1], stretching dark values.
    """
    return torch.log((x + 0.01) / 0.01) / math.log(1.01 / 0.01)


@dataclass
class RelationResult:
    """What a relation extractor produces.

    Attributes:
        relation: the relation map R_M, ``(B, 1, H, W)``.
        relation_log: a log-compressed copy for network inputs, ``(B, 1, H, W)``
            (``log1p(R_M)`` for ``paper``/``exact``; the release's normalised map for
            ``reference``).
        mask: over-exposure mask M_R, 1 where a pixel is over-exposed, ``(B, 1, H, W)``.
        k_l: intensity scale K_L per image, ``(B,)``.
        k_theta: flat-normal cosine ratio cos_N / cos_F, ``(1, 1, H, W)``
            (``(B, 1, H, W)`` for crops or per-image heights).
        gain: the per-pixel gain applied to the far image before the difference,
            ``(B, 1, H, W)``.
        h_near: the near height h_N the geometry used, per image ``(B,)``.
    """

    relation: Tensor
    relation_log: Tensor
    mask: Tensor
    k_l: Tensor
    k_theta: Tensor
    gain: Tensor
    h_near: Tensor


def flat_cosines(
    height: int,
    width: int,
    h_near: float | Tensor,
    h_far: float,
    grid: str = "convention",
    dtype: torch.dtype = torch.float32,
    device: torch.device | str = "cpu",
    crop: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """cos_N, cos_F and cos_F - cos_N for a flat sample lit from (0, 0, h), each ``(B, 1, H, W)``.

    Args:
        grid: ``convention`` uses the pixel grid of CONVENTIONS section 1; ``reference``
            measures the radius from pixel ((H-1)/2, (W-1)/2) in units of H/2 (W/2)
            pixels, as the authors' release does.
        crop: ``(B, 4)`` windows ``(top, left, full_h, full_w)`` of a larger sample the
            images are crops of (see :func:`nfp.physics.render.grid_coords`); ``None``: B = 1,
            the whole sample.
        h_near: one height, or one per image ``(B,)`` (cos_N and the difference then have
            B images).

    The difference uses the conjugate form rho^2 (1/h_N^2 - 1/h_F^2) / (L_N L_F (L_N + L_F))
    with L = sqrt(1 + rho^2 / h^2), which stays accurate near the centre where the two
    cosines are almost equal. It is >= 0 when h_N < h_F.
    """
    try:
        ys, xs = grid_coords(height, width, crop, grid)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    # The conjugate form has no cancellation, so float32 is accurate (and twice as fast
    # as float64 on 4096-px images); float64 outputs are computed in float64.
    work = torch.float64 if dtype == torch.float64 else torch.float32
    ys, xs = ys.to(device=device, dtype=work), xs.to(device=device, dtype=work)
    rho2 = ys[:, :, None] ** 2 + xs[:, None, :] ** 2
    if isinstance(h_near, Tensor):
        h_near = h_near.to(device=device, dtype=work).view(-1, 1, 1)
    len_n = torch.sqrt(1 + rho2 / h_near**2)
    len_f = torch.sqrt(1 + rho2 / h_far**2)
    diff = rho2 * (1 / h_near**2 - 1 / h_far**2) / (len_n * len_f * (len_n + len_f))
    out = (1 / len_n, 1 / len_f, diff)
    return tuple(t.unsqueeze(1).to(dtype=dtype) for t in out)


def estimate_kl(
    near: Tensor,
    far: Tensor,
    mode: str,
    nominal: float,
    window: int = 1,
    clip_level: float = 0.99,
    min_unsaturated: float = 0.5,
    crop: Tensor | None = None,
) -> Tensor:
    """Intensity scale K_L = I_N[c] / I_F[c] per image, ``(B,)``.

    Args:
        near, far: clipped linear captures ``(B, 3, H, W)``.
        mode: ``nominal`` returns ``nominal``; ``centre`` is the ratio of the RGB-mean
            images over the unsaturated pixels of the central ``window`` (over all of the
            window's pixels when none is unsaturated: the paper's plain centre ratio);
            ``auto`` is ``centre`` when at least ``min_unsaturated`` of the window is
            unsaturated and the far centre is not black, else ``nominal``.
        nominal: (h_F / h_N)^2 times the near/far exposure ratio.
        clip_level: a pixel whose RGB max reaches this in either image is saturated.
        crop: ``(B, 4)`` windows ``(top, left, full_h, full_w)`` of a larger sample: the
            central window is the *sample's*; an image whose crop does not hold all of it
            gets ``nominal`` (the centre ratio of a flat sample under ideal captures).
    """
    check_choice("relation.kl", mode, KL_MODES)
    b, _, h, w = near.shape
    nominal_t = torch.full((b,), float(nominal), dtype=near.dtype, device=near.device)
    if mode == "nominal":
        return nominal_t
    window = max(1, min(window, h, w))
    if crop is None:
        crop = torch.tensor([[0, 0, h, w]]).expand(b, 4)
    crop = torch.as_tensor(crop).long().cpu()
    # Where the sample's central window (window 1 of 256 px: pixel 127) falls in each image.
    r0 = (crop[:, 2] - window) // 2 - crop[:, 0]
    c0 = (crop[:, 3] - window) // 2 - crop[:, 1]
    inside = (r0 >= 0) & (r0 + window <= h) & (c0 >= 0) & (c0 + window <= w)
    r0, c0 = r0.clamp(0, h - window).tolist(), c0.clamp(0, w - window).tolist()
    n_win = torch.stack([near[i, :, r : r + window, c : c + window] for i, (r, c)
                         in enumerate(zip(r0, c0, strict=True))])
    f_win = torch.stack([far[i, :, r : r + window, c : c + window] for i, (r, c)
                         in enumerate(zip(r0, c0, strict=True))])
    ok = (n_win.amax(1) < clip_level) & (f_win.amax(1) < clip_level)  # (B, win, win)
    n_lum, f_lum = n_win.mean(1), f_win.mean(1)
    any_ok = ok.flatten(1).any(1)
    # The paper's ratio when every pixel is saturated: weight all pixels equally.
    weight = torch.where(any_ok.view(-1, 1, 1), ok, torch.ones_like(ok)).to(near.dtype)
    n_mean = (n_lum * weight).sum((1, 2)) / weight.sum((1, 2))
    f_mean = (f_lum * weight).sum((1, 2)) / weight.sum((1, 2))
    centre = n_mean / f_mean.clamp_min(DARK_FLOOR)
    inside = inside.to(near.device)
    if mode == "centre":
        return torch.where(inside, centre, nominal_t)
    usable = (ok.to(near.dtype).mean((1, 2)) >= min_unsaturated) & (f_mean > DARK_FLOOR)
    return torch.where(usable & inside, centre, nominal_t)


class RelationExtractor:
    """Base class of the relation plugins.

    Subclasses set ``theta_power`` (the exponent of K_theta in the far-image gain) and
    implement :meth:`relation_map`.

    Args:
        kl: K_L estimate, ``nominal``, ``centre`` or ``auto`` (see :func:`estimate_kl`);
            ``None`` takes the variant's ``default_kl``.
        window: side of the central window used for K_L (1 = the centre pixel); ``None``
            takes the variant's ``default_window``.
        threshold: over-exposure threshold of the mask M_R (RGB max of the near or the
            gained far image).
        eps: floor of the relation map's denominator (it is 0 at the centre pixel).
        clip_level: pixel value at which a capture counts as saturated for K_L.
        min_unsaturated: fraction of the K_L window that must be unsaturated for ``auto``
            to trust the centre ratio.
        mask_from: ``denoised`` (M_R of the pair given) or ``raw`` (M_R of the undenoised
            captures passed as ``raw``, see :meth:`__call__`).
        heights: ``nominal`` (the geometry of the h_N given) or ``kl`` (of the h_N the
            measured K_L implies, :meth:`near_height`; h_N itself where K_L falls back to
            ``nominal``).
        height_range: the plausible ``kl`` heights, as multiples of the h_N given; a K_L
            implying one outside is not a height cue (a highlight moved into the window by
            the shots' x, y offsets) and gets the h_N given.
    """

    theta_power: int = 1
    grid: str = "convention"
    default_kl: str = "centre"
    default_window: int = 1

    def __init__(
        self,
        kl: str | None = None,
        window: int | None = None,
        threshold: float = 0.95,
        eps: float = 1e-4,
        clip_level: float = 0.99,
        min_unsaturated: float = 0.5,
        mask_from: str = "denoised",
        heights: str = "nominal",
        height_range: tuple[float, float] = (0.5, 2.0),
    ) -> None:
        kl = self.default_kl if kl is None else kl
        window = self.default_window if window is None else window
        check_choice("relation.kl", kl, KL_MODES)
        check_choice("relation.mask_from", mask_from, MASK_SOURCES)
        check_choice("relation.heights", heights, HEIGHT_MODES)
        lo, hi = (float(v) for v in height_range)
        if not 0 < lo <= 1 <= hi:
            raise ConfigError(f"relation.height_range must be [lo, hi] with 0 < lo <= 1 <= hi, "
                              f"got {list(height_range)}")
        if window < 1:
            raise ConfigError(f"relation.window must be >= 1, got {window}")
        if eps <= 0:
            raise ConfigError(f"relation.eps must be > 0, got {eps}")
        self.kl, self.window, self.threshold, self.eps = kl, window, threshold, eps
        self.clip_level, self.min_unsaturated = clip_level, min_unsaturated
        self.mask_from, self.heights, self.height_range = mask_from, heights, (lo, hi)

    def measure_kl(self, near: Tensor, far: Tensor, h_near: float, h_far: float,
                   exposure_ratio: float = 1.0, crop: Tensor | None = None) -> Tensor:
        """K_L ``(B,)`` of this extractor's mode and window (:func:`estimate_kl`).

        Measure it on the *undenoised* captures ``(B, 3, H, W)``: a denoiser is trained
        for the image as a whole, not for the exact level of the few centre pixels (the
        shipped one returns about 0 there on photos), while a window mean of the raw
        pixels averages their noise out.
        """
        nominal = (h_far / h_near) ** 2 * exposure_ratio
        return estimate_kl(near, far, self.kl, nominal, self.window, self.clip_level,
                           self.min_unsaturated, crop)

    def near_height(self, k_l: Tensor, h_near: float, h_far: float,
                    exposure_ratio: float = 1.0) -> Tensor:
        """h_N ``(B,)`` of the geometry: ``h_far sqrt(exposure_ratio / K_L)`` for ``kl``
        (K_L = exposure_ratio (z_F / z_N)^2 at the centre of a flat sample) where that is
        inside ``height_range``, else ``h_near``; ``h_near`` itself for ``nominal``.

        Raises:
            ConfigError: the upper bound reaches ``h_far`` (the two shots would swap).
        """
        if self.heights == "nominal":
            return torch.full_like(k_l, float(h_near))
        lo, hi = (f * h_near for f in self.height_range)
        if hi >= h_far:
            raise ConfigError(f"relation.height_range reaches h_F: {hi:g} >= {h_far:g}")
        implied = h_far * torch.sqrt(exposure_ratio / k_l.clamp_min(DARK_FLOOR))
        return torch.where((implied >= lo) & (implied <= hi), implied, float(h_near))

    def __call__(
        self, near: Tensor, far: Tensor, h_near: float, h_far: float,
        exposure_ratio: float = 1.0, crop: Tensor | None = None, k_l: Tensor | None = None,
        raw: tuple[Tensor, Tensor] | None = None,
    ) -> RelationResult:
        """Relation map of a near/far pair.

        Args:
            near, far: clipped linear captures ``(B, 3, H, W)`` in [0, 1].
            h_near, h_far: capture distances h_N, h_F.
            exposure_ratio: exposure of the near shot over that of the far shot.
            crop: ``(B, 4)`` windows ``(top, left, full_h, full_w)`` when the images are
                crops of larger samples (training crops): the geometry and the K_L centre
                are those of the whole sample.
            k_l: K_L ``(B,)`` measured elsewhere (:meth:`measure_kl` on the undenoised
                captures when ``near``/``far`` are denoised); ``None``: measured here.
            raw: the undenoised near and far captures ``(B, 3, H, W)``, or their RGB max
                ``(B, 1, H, W)``, for ``mask_from=raw``; ``None``: ``near`` and ``far``
                are the captures.
        """
        _check_pair(near, far)
        _, _, h, w = near.shape
        if k_l is None:
            k_l = self.measure_kl(near, far, h_near, h_far, exposure_ratio, crop)
        elif k_l.shape != (near.shape[0],):
            raise InputError(None, f"k_l must be ({near.shape[0]},), got {tuple(k_l.shape)}")
        k_l = k_l.to(near)
        h_n = self.near_height(k_l, h_near, h_far, exposure_ratio)
        # Nominal heights keep the one (1, 1, H, W) geometry the whole batch shares.
        cos_n, cos_f, cos_gap = flat_cosines(h, w, h_n if self.heights == "kl" else h_near,
                                              h_far, self.grid, near.dtype, near.device, crop)
        k_theta = cos_n / cos_f
        gain = k_l.view(-1, 1, 1, 1) * k_theta**self.theta_power
        relation, relation_log = self.relation_map(near, far, gain, cos_n, cos_f, cos_gap)
        m_near, m_far = (near, far)
        if self.mask_from == "raw" and raw is not None:
            m_near, m_far = raw
            want = (near.shape[0], h, w)
            for t in raw:  # broadcasting a wrong shape would give a wrong mask silently
                if t.dim() != 4 or t.shape[1] not in (1, 3) or (t.shape[0], *t.shape[2:]) != want:
                    raise InputError(None, f"raw captures must be (B, 3 or 1, H, W) like "
                                     f"{tuple(near.shape)}, got {tuple(t.shape)}")
        mask = self.over_exposure(m_near, self.mask_gain(k_l, gain) * m_far)
        return RelationResult(relation, relation_log, mask, k_l, k_theta, gain, h_n)

    def relation_map(
        self, near: Tensor, far: Tensor, gain: Tensor, cos_n: Tensor, cos_f: Tensor,
        cos_gap: Tensor,
    ) -> tuple[Tensor, Tensor]:
        """R_M and its log-compressed copy, each ``(B, 1, H, W)``.

        The default is Eq. 5 on RGB-mean images:
        |I_N - gain I_F| / max(cos_N |cos_N - cos_F|, eps).
        """
        diff = (near.mean(1, keepdim=True) - gain * far.mean(1, keepdim=True)).abs()
        relation = diff / (cos_n * cos_gap.abs()).clamp_min(self.eps)
        return relation, torch.log1p(relation)

    def mask_gain(self, k_l: Tensor, gain: Tensor) -> Tensor:
        """Gain of the far image that the over-exposure mask looks at (``gain`` here)."""
        return gain

    def over_exposure(self, near: Tensor, gained_far: Tensor) -> Tensor:
        """M_R: 1 where the RGB max of the near or the gained far image exceeds the threshold."""
        flagged = (near.amax(1, keepdim=True) > self.threshold) | (
            gained_far.amax(1, keepdim=True) > self.threshold
        )
        return flagged.to(near.dtype)


def _check_pair(near: Tensor, far: Tensor) -> None:
    if near.dim() != 4 or near.shape[1] != 3:
        raise InputError(None, f"near image must be (B, 3, H, W), got {tuple(near.shape)}")
    if far.shape != near.shape:
        raise InputError(None, f"far image {tuple(far.shape)} does not match near image "
                         f"{tuple(near.shape)}; register and resample the pair first")
    for name, t in (("near", near), ("far", far)):
        if not torch.isfinite(t).all():
            raise InputError(None, f"{name} image contains NaN or inf values")
