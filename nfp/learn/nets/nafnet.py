"""NAFNet building blocks (Chen et al., ECCV 2022) and the U-Nets nfp builds from them.

One module for every network of the project: the denoiser and single-branch predictor
are :class:`NAFUNet`; the two-branch predictors are :class:`TwoBranchNet`, whose module
names match the authors' released ``TwoBranchNet`` so their checkpoints load strictly.
Inputs of any size are zero-padded (right and bottom) to a multiple of 2^levels and the
output is cropped back.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn


@dataclass(frozen=True)
class NetSizes:
    """U-Net sizes: channels at the finest level (doubling per level), NAFBlocks per
    encoder level, at the bottleneck and per decoder level. Defaults: the release."""

    width: int = 32
    enc_blocks: tuple[int, ...] = (2, 2, 4, 8)
    middle_blocks: int = 12
    dec_blocks: tuple[int, ...] = (2, 2, 2, 2)

    def __post_init__(self) -> None:
        object.__setattr__(self, "enc_blocks", tuple(self.enc_blocks))
        object.__setattr__(self, "dec_blocks", tuple(self.dec_blocks))
        if len(self.enc_blocks) != len(self.dec_blocks):
            raise ValueError(f"enc_blocks {self.enc_blocks} and dec_blocks {self.dec_blocks} "
                             "have different numbers of levels")

    @classmethod
    def of(cls, sizes: NetSizes | Mapping[str, Any] | None) -> NetSizes:
        """Sizes from a config mapping (``model=small|paper``), or the defaults."""
        if sizes is None or isinstance(sizes, NetSizes):
            return sizes or cls()
        return cls(**dict(sizes))


class LayerNorm2d(nn.Module):
    """Layer norm over the channels of each pixel, ``(B, C, H, W)`` -> same."""

    def __init__(self, channels: int, eps: float = 1e-6) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.ones(channels))
        self.bias = nn.Parameter(torch.zeros(channels))
        self.eps = eps

    def forward(self, x: Tensor) -> Tensor:
        # The fused kernel over a channels-last view: 1.7x faster forward and backward on a
        # CPU than the mean / variance / affine ops written out. The output keeps the
        # input's memory format (NCHW in training, channels-last at inference).
        y = F.layer_norm(x.permute(0, 2, 3, 1), (x.shape[1],), self.weight, self.bias,
                         self.eps).permute(0, 3, 1, 2)
        return y if x.is_contiguous(memory_format=torch.channels_last) else y.contiguous()


class SimpleGate(nn.Module):
    """Split the channels in two halves and multiply them: ``(B, 2C, H, W)`` -> ``(B, C, H, W)``."""

    def forward(self, x: Tensor) -> Tensor:
        a, b = x.chunk(2, dim=1)
        return a * b


class NAFBlock(nn.Module):
    """Nonlinear-activation-free block: depthwise conv + simple gate + channel attention,
    then a gated feed-forward; both residual with learned (zero-initialised) scales."""

    def __init__(self, c: int, dw_expand: int = 2, ffn_expand: int = 2, dropout: float = 0.0):
        super().__init__()
        dw = c * dw_expand
        self.conv1 = nn.Conv2d(c, dw, 1)
        self.conv2 = nn.Conv2d(dw, dw, 3, padding=1, groups=dw)
        self.conv3 = nn.Conv2d(dw // 2, c, 1)
        self.sca = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Conv2d(dw // 2, dw // 2, 1))
        self.sg = SimpleGate()
        ffn = ffn_expand * c
        self.conv4 = nn.Conv2d(c, ffn, 1)
        self.conv5 = nn.Conv2d(ffn // 2, c, 1)
        self.norm1 = LayerNorm2d(c)
        self.norm2 = LayerNorm2d(c)
        self.dropout1 = nn.Dropout(dropout) if dropout > 0 else nn.Identity()
        self.dropout2 = nn.Dropout(dropout) if dropout > 0 else nn.Identity()
        self.beta = nn.Parameter(torch.zeros(1, c, 1, 1))
        self.gamma = nn.Parameter(torch.zeros(1, c, 1, 1))

    def forward(self, inp: Tensor) -> Tensor:
        x = self.sg(self.conv2(self.conv1(self.norm1(inp))))
        x = self.dropout1(self.conv3(x * self.sca(x)))
        y = inp + x * self.beta
        x = self.dropout2(self.conv5(self.sg(self.conv4(self.norm2(y)))))
        return y + x * self.gamma


def _stage(c: int, n: int) -> nn.Sequential:
    return nn.Sequential(*[NAFBlock(c) for _ in range(n)])


def build_encoder(
    width: int, enc_blocks: Sequence[int], middle_blocks: int
) -> tuple[nn.ModuleList, nn.ModuleList, nn.Sequential, int]:
    """Encoder stages, stride-2 2x2 downsamplers and the middle stage; returns its width."""
    encoders, downs = nn.ModuleList(), nn.ModuleList()
    chan = width
    for n in enc_blocks:
        encoders.append(_stage(chan, n))
        downs.append(nn.Conv2d(chan, 2 * chan, 2, 2))
        chan *= 2
    return encoders, downs, _stage(chan, middle_blocks), chan


def build_decoder(chan: int, dec_blocks: Sequence[int]) -> tuple[nn.ModuleList, nn.ModuleList]:
    """Upsamplers (1x1 conv without bias + PixelShuffle) and decoder stages from ``chan``."""
    ups, decoders = nn.ModuleList(), nn.ModuleList()
    for n in dec_blocks:
        ups.append(nn.Sequential(nn.Conv2d(chan, chan * 2, 1, bias=False), nn.PixelShuffle(2)))
        chan //= 2
        decoders.append(_stage(chan, n))
    return ups, decoders


def encode(
    x: Tensor, encoders: nn.ModuleList, downs: nn.ModuleList, middle: nn.Module
) -> tuple[Tensor, list[Tensor]]:
    """Bottleneck features and the skips of every level (finest first)."""
    skips = []
    for encoder, down in zip(encoders, downs, strict=True):
        x = encoder(x)
        skips.append(x)
        x = down(x)
    return middle(x), skips


def decode(x: Tensor, ups: nn.ModuleList, decoders: nn.ModuleList, skips: list[Tensor]) -> Tensor:
    """Upsample, add the skip of the level, decode; skips finest first."""
    for decoder, up, skip in zip(decoders, ups, skips[::-1], strict=True):
        x = decoder(up(x) + skip)
    return x


def pad_to_multiple(x: Tensor, multiple: int) -> Tensor:
    """Zero-pad right and bottom so H and W are multiples of ``multiple``."""
    h, w = x.shape[-2:]
    return F.pad(x, (0, (-w) % multiple, 0, (-h) % multiple))


class NAFUNet(nn.Module):
    """A NAFNet U-Net: ``(B, in_channels, H, W)`` -> ``(B, out_channels, H, W)``.

    Args:
        in_channels, out_channels: channel counts.
        sizes: U-Net sizes (:class:`NetSizes` or a mapping of its fields).
        activation: ``tanh`` to bound the output to [-1, 1], or ``none``.
    """

    def __init__(self, in_channels: int, out_channels: int,
                 sizes: NetSizes | Mapping[str, Any] | None = None,
                 activation: str = "none") -> None:
        super().__init__()
        sz = NetSizes.of(sizes)
        self.in_channels, self.out_channels = in_channels, out_channels
        self.intro = nn.Conv2d(in_channels, sz.width, 3, padding=1)
        self.encoders, self.downs, self.middle_blks, chan = build_encoder(
            sz.width, sz.enc_blocks, sz.middle_blocks
        )
        self.ups, self.decoders = build_decoder(chan, sz.dec_blocks)
        self.ending = nn.Conv2d(sz.width, out_channels, 3, padding=1)
        self.activation = nn.Tanh() if activation == "tanh" else nn.Identity()
        self.padder_size = 2 ** len(sz.enc_blocks)

    def forward(self, inp: Tensor) -> Tensor:
        h, w = inp.shape[-2:]
        if inp.shape[1] != self.in_channels:
            raise ValueError(f"expected {self.in_channels} input channels, got {inp.shape[1]}")
        x, skips = encode(self.intro(pad_to_multiple(inp, self.padder_size)), self.encoders,
                          self.downs, self.middle_blks)
        x = decode(x, self.ups, self.decoders, skips)
        return self.activation(self.ending(x))[:, :, :h, :w]


class TwoBranchNet(nn.Module):
    """The paper's two-branch predictor (Sec. 3.2.2), module names as in the release.

    Branch 1 (``albedo``) encodes the image features and decodes d and s; branch 2
    (``specular``) encodes the relation features, and its decoder starts from both
    bottlenecks (concatenated) and adds both branches' skips (concatenated), giving n and
    r. Input ``(B, in_albedo + in_specular, H, W)``, output ``(B, 10, H, W)`` in [-1, 1],
    order n d r s.
    """

    def __init__(self, in_albedo: int = 18, in_specular: int = 3,
                 sizes: NetSizes | Mapping[str, Any] | None = None) -> None:
        super().__init__()
        sz = NetSizes.of(sizes)
        self.in_albedo, self.in_specular = in_albedo, in_specular
        self.intro_albedo = nn.Conv2d(in_albedo, sz.width, 3, padding=1)
        self.intro_specular = nn.Conv2d(in_specular, sz.width, 3, padding=1)
        self.albedoMap = nn.Sequential(nn.Conv2d(sz.width, 6, 3, padding=1), nn.Tanh())
        self.specularMap = nn.Sequential(nn.Conv2d(2 * sz.width, 4, 3, padding=1), nn.Tanh())
        self.encoders_albedo, self.downs_albedo, self.middle_blks_albedo, chan = build_encoder(
            sz.width, sz.enc_blocks, sz.middle_blocks
        )
        self.encoders_specular, self.downs_specular, self.middle_blks_specular, _ = (
            build_encoder(sz.width, sz.enc_blocks, sz.middle_blocks)
        )
        self.ups_albedo, self.decoders_albedo = build_decoder(chan, sz.dec_blocks)
        self.ups_specular, self.decoders_specular = build_decoder(2 * chan, sz.dec_blocks)
        self.padder_size = 2 ** len(sz.enc_blocks)

    def forward(self, inp: Tensor) -> Tensor:
        h, w = inp.shape[-2:]
        if inp.shape[1] != self.in_albedo + self.in_specular:
            raise ValueError(f"expected {self.in_albedo + self.in_specular} input channels "
                             f"({self.in_albedo} + {self.in_specular}), got {inp.shape[1]}")
        inp = pad_to_multiple(inp, self.padder_size)
        inp_a, inp_s = torch.split(inp, [self.in_albedo, self.in_specular], dim=1)
        feat_a, skips_a = encode(self.intro_albedo(inp_a), self.encoders_albedo,
                                 self.downs_albedo, self.middle_blks_albedo)
        feat_s, skips_s = encode(self.intro_specular(inp_s), self.encoders_specular,
                                 self.downs_specular, self.middle_blks_specular)
        d_s = self.albedoMap(decode(feat_a, self.ups_albedo, self.decoders_albedo, skips_a))
        # The release concatenates bottlenecks as [specular, albedo] but skips as
        # [albedo, specular]; kept so its weights mean the same here.
        skips = [torch.cat([a, s], dim=1) for a, s in zip(skips_a, skips_s, strict=True)]
        x = decode(torch.cat([feat_s, feat_a], dim=1), self.ups_specular, self.decoders_specular,
                   skips)
        n_r = self.specularMap(x)
        out = torch.cat([n_r[:, :3], d_s[:, :3], n_r[:, 3:], d_s[:, 3:]], dim=1)
        return out[:, :, :h, :w]
