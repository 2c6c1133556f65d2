"""The SVBRDF container: four maps of one or more materials (CONVENTIONS section 2)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from nfp.errors import InputError

MAP_NAMES: tuple[str, ...] = ("normal", "diffuse", "roughness", "specular")
MAP_CHANNELS: dict[str, int] = {"normal": 3, "diffuse": 3, "roughness": 1, "specular": 3}
NETWORK_CHANNELS = 10  # n(3) d(3) r(1) s(3)


@dataclass
class SVBRDF:
    """Normal, diffuse, roughness and specular maps of a batch of materials.

    Attributes:
        n: unit tangent-space normals, OpenGL (+y up), ``(B, 3, H, W)``.
        d: diffuse albedo in [0, 1], ``(B, 3, H, W)``.
        r: roughness in [0, 1] (GGX alpha = r^2), ``(B, 1, H, W)``.
        s: specular F0 in [0, 1], ``(B, 3, H, W)``.
    """

    n: Tensor
    d: Tensor
    r: Tensor
    s: Tensor

    # ---- shape -------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int, int]:
        """``(B, H, W)``."""
        b, _, h, w = self.n.shape
        return b, h, w

    @property
    def batch_size(self) -> int:
        return self.n.shape[0]

    @property
    def resolution(self) -> tuple[int, int]:
        return self.n.shape[-2], self.n.shape[-1]

    @property
    def device(self) -> torch.device:
        return self.n.device

    @property
    def dtype(self) -> torch.dtype:
        return self.n.dtype

    def maps(self) -> dict[str, Tensor]:
        return {"normal": self.n, "diffuse": self.d, "roughness": self.r, "specular": self.s}

    @classmethod
    def from_maps(cls, maps: dict[str, Tensor]) -> SVBRDF:
        return cls(maps["normal"], maps["diffuse"], maps["roughness"], maps["specular"])

    # ---- validation --------------------------------------------------------------
    def validate(self, source: str | None = None, atol: float = 1e-3) -> SVBRDF:
        """Check shapes, finiteness and ranges; return ``self``.

        Raises:
            InputError: naming ``source`` (a file or description) and the problem.
        """
        maps = self.maps()
        ref = self.n
        if ref.dim() != 4:
            raise InputError(source, f"normal map must be (B, 3, H, W), got {tuple(ref.shape)}")
        b, _, h, w = ref.shape
        for name, t in maps.items():
            want = (b, MAP_CHANNELS[name], h, w)
            if tuple(t.shape) != want:
                raise InputError(source, f"{name} map has shape {tuple(t.shape)}, expected {want}")
            if not torch.isfinite(t).all():
                bad = int((~torch.isfinite(t)).sum())
                raise InputError(source, f"{name} map has {bad} non-finite values (NaN or inf)")
            if t.device != ref.device or t.dtype != ref.dtype:
                raise InputError(source, f"{name} map is on {t.device}/{t.dtype}, "
                                 f"normal on {ref.device}/{ref.dtype}")
        for name in ("diffuse", "roughness", "specular"):
            t = maps[name]
            lo, hi = float(t.min()), float(t.max())
            if lo < -atol or hi > 1 + atol:
                raise InputError(source, f"{name} values span [{lo:.4g}, {hi:.4g}], "
                                 "outside [0, 1]")
        norm = self.n.pow(2).sum(1).sqrt()
        err = float((norm - 1).abs().max())
        if err > atol:
            raise InputError(source, f"normal map is not unit length (max |len - 1| = {err:.3g})")
        return self

    # ---- network space -----------------------------------------------------------
    def to_network(self) -> Tensor:
        """The 10-channel network tensor in [-1, 1], order n d r s, ``(B, 10, H, W)``.

        Normals are already in [-1, 1]; the other maps map as ``2 x - 1``.
        """
        return torch.cat([self.n, self.d * 2 - 1, self.r * 2 - 1, self.s * 2 - 1], dim=1)

    @classmethod
    def from_network(cls, t: Tensor, inplace: bool = False) -> SVBRDF:
        """Inverse of :meth:`to_network` for network outputs ``(B, 10, H, W)``.

        Normals are renormalised (a network need not output unit vectors) and the other
        maps are clamped to [0, 1]. ``inplace`` converts ``t`` itself and returns views of
        it (saves a full copy: 670 MB at 4096 px).
        """
        if t.dim() != 4 or t.shape[1] != NETWORK_CHANNELS:
            raise ValueError(f"expected (B, 10, H, W) network tensor, got {tuple(t.shape)}")
        if inplace:
            t[:, 0:3].mul_(inverse_length(t[:, 0:3]))
            t[:, 3:].add_(1).div_(2).clamp_(0, 1)
            return cls(t[:, 0:3], t[:, 3:6], t[:, 6:7], t[:, 7:10])
        n = normalize(t[:, 0:3])
        d = ((t[:, 3:6] + 1) / 2).clamp(0, 1)
        r = ((t[:, 6:7] + 1) / 2).clamp(0, 1)
        s = ((t[:, 7:10] + 1) / 2).clamp(0, 1)
        return cls(n, d, r, s)

    # ---- tensor-like helpers -----------------------------------------------------
    def to(self, *args, **kwargs) -> SVBRDF:
        return SVBRDF(*(t.to(*args, **kwargs) for t in (self.n, self.d, self.r, self.s)))

    def __getitem__(self, idx: int | slice) -> SVBRDF:
        """Batch indexing that keeps the batch dimension (``svbrdf[i]`` is ``(1, C, H, W)``)."""
        if isinstance(idx, int):
            idx = slice(idx, idx + 1 if idx != -1 else None)
        return SVBRDF(self.n[idx], self.d[idx], self.r[idx], self.s[idx])

    @staticmethod
    def cat(items: list[SVBRDF]) -> SVBRDF:
        return SVBRDF(*(torch.cat([getattr(m, k) for m in items]) for k in "ndrs"))

    def center_crop(self, size: int) -> SVBRDF:
        """The central ``size x size`` window (the test protocol's crop)."""
        h, w = self.resolution
        if size > h or size > w:
            raise InputError(None, f"cannot crop {h}x{w} maps to {size}x{size}")
        top, left = (h - size) // 2, (w - size) // 2
        return self.crop(top, left, size)

    def crop(self, top: int, left: int, size: int) -> SVBRDF:
        sl = (slice(None), slice(None), slice(top, top + size), slice(left, left + size))
        return SVBRDF(self.n[sl], self.d[sl], self.r[sl], self.s[sl])

    def resize(self, size: int) -> SVBRDF:
        """Bilinear (area when shrinking) resampling to ``size x size``; normals renormalised."""
        h, _ = self.resolution
        mode = "area" if size < h else "bilinear"

        def rs(t: Tensor) -> Tensor:
            if mode == "area":
                return torch.nn.functional.interpolate(t, size=(size, size), mode="area")
            return torch.nn.functional.interpolate(
                t, size=(size, size), mode="bilinear", align_corners=True
            )

        return SVBRDF(normalize(rs(self.n)), rs(self.d).clamp(0, 1), rs(self.r).clamp(0, 1),
                      rs(self.s).clamp(0, 1))

    @classmethod
    def constant(
        cls,
        d: tuple[float, float, float] | float,
        r: float,
        s: tuple[float, float, float] | float,
        size: int,
        batch: int = 1,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
    ) -> SVBRDF:
        """A flat material with uniform maps, ``(batch, C, size, size)``."""

        def full(v: tuple[float, ...] | float, c: int) -> Tensor:
            vals = torch.as_tensor(v, dtype=dtype, device=device).reshape(-1)
            vals = vals.expand(c) if vals.numel() == 1 else vals
            return vals.view(1, c, 1, 1).expand(batch, c, size, size).clone()

        n = torch.zeros(batch, 3, size, size, dtype=dtype, device=device)
        n[:, 2] = 1
        return cls(n, full(d, 3), full(r, 1), full(s, 3))


def inverse_length(v: Tensor, dim: int = 1, eps: float = 1e-12) -> Tensor:
    """``1 / max(|v|, eps)`` along ``dim`` (kept as a size-1 dimension)."""
    # Not v.norm(dim=1): on a CPU that strided reduction of an NCHW tensor is about 40x
    # slower than the sum of squares (it was 6 % of a joint training step).
    return v.pow(2).sum(dim, keepdim=True).clamp_min(eps * eps).rsqrt()


def normalize(v: Tensor, dim: int = 1, eps: float = 1e-12) -> Tensor:
    """Unit vectors along ``dim``; zero vectors stay finite."""
    return v * inverse_length(v, dim, eps)
