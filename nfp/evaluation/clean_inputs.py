"""How a model treats clean captures: issue 12's two criteria on them, as measurements.

- **Constancy**: a constant material (flat normals) whose near centre saturates must come
  back constant: each estimated map within :data:`CONSTANCY_RMSE` of its own mean, inside
  the saturated disc and outside it (the clipped highlight holds no information, so a
  model that invents structure there shows it as a disc or a ring).
- **Denoiser change**: an ideal capture must leave the denoiser within
  :data:`DENOISER_CHANGE` of itself (mean absolute difference over the capture's mean).

``tests/learn/test_inference.py`` asserts both on the shipped default;
``benchmarks/clean_inputs.py`` measures them for any checkpoint and draws them.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from nfp.learn.data import quantize
from nfp.learn.fill import DEFAULT_FILL
from nfp.learn.inference import DEFAULT_SYMMETRIES, Estimate, estimate
from nfp.learn.model import MaterialModel
from nfp.physics.render import DEFAULT_LAMP_INTENSITY, capture_pair
from nfp.physics.svbrdf import SVBRDF

CONSTANCY_RMSE = 0.02
DENOISER_CHANGE = 0.10
SATURATED = 0.99  # a near pixel whose RGB max is above this is in the clipped disc
# (d, r, s): grey dielectrics from dark to bright and from smooth to matte, two coloured
# ones (a red-brown and a blue paint), a rough semi-metallic finish and metals; each clips
# the near centre at the synthetic geometry (CONVENTIONS section 1), the metals and the
# rough finish over a wide disc; the far centre of the smooth metal and of the three
# smoothest dielectrics clips too.
Colour = float | tuple[float, float, float]
CONSTANTS: tuple[tuple[Colour, float, float], ...] = (
    (0.3, 0.3, 0.04), (0.05, 0.25, 0.6), (0.15, 0.2, 0.04), (0.5, 0.15, 0.04),
    (0.1, 0.1, 0.1), ((0.5, 0.2, 0.1), 0.2, 0.04), ((0.1, 0.3, 0.5), 0.15, 0.04),
    (0.2, 0.5, 0.3), (0.05, 0.4, 0.9))


@dataclass
class Constancy:
    """One constant material's estimate (``inside``/``outside``: map name -> mean per-pixel
    RMS deviation of the estimated map from its own mean, in [0, 1] map space)."""

    material: tuple[Colour, float, float]
    disc_px: int
    inside: dict[str, float]
    outside: dict[str, float]
    near: Tensor  # the 8-bit captures given to the model (1, 3, H, W)
    far: Tensor
    estimate: Estimate

    @property
    def passed(self) -> bool:
        return max(*self.inside.values(), *self.outside.values()) < CONSTANCY_RMSE


def deviation(t: Tensor) -> Tensor:
    """Per-pixel RMS over channels of ``t`` ``(1, C, H, W)`` about its mean: ``(H, W)``."""
    return (t[0] - t[0].mean((1, 2), keepdim=True)).pow(2).mean(0).sqrt()


@torch.no_grad()
def constancy(model: MaterialModel, d: Colour, r: float, s: float, size: int = 256,
              symmetries: int = DEFAULT_SYMMETRIES, fill: str = DEFAULT_FILL) -> Constancy:
    """Estimate the constant material ``(d, r, s)`` from its 8-bit ideal captures at the
    model's capture distances.

    Raises:
        ValueError: the near capture does not saturate anywhere (no disc to measure).
    """
    h_n, h_f = float(model.capture["near"]), float(model.capture["far"])
    near, far = capture_pair(SVBRDF.constant(d=d, r=r, s=s, size=size), h_n, h_f,
                             DEFAULT_LAMP_INTENSITY)
    disc = (near.amax(1) > SATURATED)[0]
    if not disc.any():
        raise ValueError(f"the near capture of d={d}, r={r}, s={s} does not saturate")
    near, far = quantize(near, 2.2, 8), quantize(far, 2.2, 8)
    est = estimate(model, near, far, h_n, h_f, symmetries=symmetries, fill=fill)
    m = est.svbrdf
    devs = {"normal": deviation((m.n + 1) / 2), "diffuse": deviation(m.d),
            "roughness": deviation(m.r), "specular": deviation(m.s)}
    return Constancy((d, r, s), int(disc.sum()),
                     {k: float(v[disc].mean()) for k, v in devs.items()},
                     {k: float(v[~disc].mean()) for k, v in devs.items()}, near, far, est)


@torch.no_grad()
def denoiser_change(model: MaterialModel, near: Tensor, far: Tensor) -> tuple[float, float]:
    """Relative change the denoiser makes to captures ``(1, 3, H, W)``, near and far: mean
    absolute difference over the capture's mean."""
    model.eval()
    near_out, far_out = model.denoiser(near, far)

    def change(got: Tensor, want: Tensor) -> float:
        return float((got - want).abs().mean() / want.mean())

    return change(near_out, near), change(far_out, far)
