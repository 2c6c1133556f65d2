"""Hand-held capture noise (paper Sec. 3.2.4, CONVENTIONS section 5).

Parametrisation (all configurable):

- Position offset of the co-located flash/camera: x, y ~ N(0, xy_std^2), z ~ N(0, z_std^2),
  drawn independently per shot; the height h + z is floored at ``min_height`` * h so a
  large negative draw cannot put the camera on or under the sample. The image keeps the
  canonical pixel grid (registration has removed the geometric change).
- Low-SNR noise: per image, sigma ~ LogNormal whose *linear-space* mean is
  ``sigma_mean_near`` / ``sigma_mean_far`` and standard deviation ``sigma_std``, i.e.
  log-space s^2 = ln(1 + std^2 / mean^2), mu = ln(mean) - s^2 / 2; sigma is capped at
  ``sigma_max``. The image gets N(0, sigma^2) per pixel and channel in linear space and
  is clipped to [0, 1].
- ``position_scale`` and ``snr_scale`` multiply the offsets and sigma (0 = none, 1 = the
  training range), for the denoising ablation.
"""

from __future__ import annotations

import torch
from torch import Tensor

from nfp.physics.noise import MIN_HEIGHT, Capture, Position, ideal_position, lognormal
from nfp.physics.render import colocated
from nfp.physics.svbrdf import SVBRDF
from nfp.registry import register


@register("noise", "handheld")
class HandheldNoise:
    """Seeded hand-held capture simulator (position offsets and low-SNR noise)."""

    def __init__(
        self,
        xy_std: float = 0.2,
        z_std: float = 1.0,
        min_height: float = MIN_HEIGHT,
        sigma_mean_near: float = 0.001,
        sigma_mean_far: float = 0.005,
        sigma_std: float = 0.03,
        sigma_max: float = 0.1,
        position_scale: float = 1.0,
        snr_scale: float = 1.0,
    ) -> None:
        self.xy_std, self.z_std, self.min_height = xy_std, z_std, min_height
        self.sigma_mean = {"near": sigma_mean_near, "far": sigma_mean_far}
        self.sigma_std, self.sigma_max = sigma_std, sigma_max
        self.position_scale, self.snr_scale = position_scale, snr_scale

    def positions(self, ideal: Position, batch: int, generator: torch.Generator) -> Tensor:
        """Offset flash/camera positions around the ideal one, ``(B, 3)``.

        Args:
            ideal: a height h (the point (0, 0, h)) or an (x, y, z) position.
        """
        base = ideal_position(ideal)
        std = torch.tensor([self.xy_std, self.xy_std, self.z_std]) * self.position_scale
        pos = base + torch.randn(batch, 3, generator=generator) * std
        pos[:, 2] = pos[:, 2].clamp_min(self.min_height * float(base[2]))
        return pos

    def sigmas(self, shot: str, batch: int, generator: torch.Generator) -> Tensor:
        """Per-image noise levels of the ``near`` or ``far`` shot, ``(B,)``."""
        sigma = lognormal(self.sigma_mean[shot], self.sigma_std, batch, generator)
        return sigma.clamp_max(self.sigma_max) * self.snr_scale

    def __call__(
        self,
        svbrdf: SVBRDF,
        near: Position,
        far: Position,
        lamp_intensity: float,
        generator: torch.Generator,
        crop: Tensor | None = None,
    ) -> Capture:
        """Noisy clipped linear captures ``(B, 3, H, W)`` of ``svbrdf`` around the ideal
        near and far positions (heights or (x, y, z)); ``crop`` ``(B, 4)`` places the maps
        in a larger sample (:func:`nfp.physics.render.grid_coords`)."""
        b = svbrdf.batch_size
        shots = {}
        for shot, ideal in (("near", near), ("far", far)):
            pos = self.positions(ideal, b, generator).to(svbrdf.device, svbrdf.dtype)
            sigma = self.sigmas(shot, b, generator).to(svbrdf.device, svbrdf.dtype)
            img = colocated(svbrdf, pos, lamp_intensity, crop)
            noise = torch.randn(img.shape, generator=generator).to(img) * sigma.view(-1, 1, 1, 1)
            shots[shot] = ((img + noise).clamp(0, 1), pos, sigma)
        return Capture(
            near=shots["near"][0], far=shots["far"][0],
            near_position=shots["near"][1], far_position=shots["far"][1],
            near_sigma=shots["near"][2], far_sigma=shots["far"][2],
        )
