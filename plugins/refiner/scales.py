"""``refiner=scales``: fit one global correction per map channel to the photos.

The estimate's diffuse and specular maps (and, with ``maps``, its roughness) each get one
shift per channel in the unconstrained space (:func:`nfp.learn.refinement.to_params`:
logits, so a shift is about a gain on dark values and keeps every value in (0, 1)): 6 or 7
numbers, normals untouched. They are fitted by Adam to the capture-model data term at
``size`` px under the prior ``shift_prior`` x the squared shifts, and then applied to the
full-resolution maps. Roughness is not shifted by default: with a hand-held shot's height
fitted too (``positions: free``), a global roughness trades with it (validation: R 5 %
worse); with the shots at their nominal positions it gains (benchmarks/RESULTS.md).

Why so few: the per-pixel fit (``refiner=maps``) needs a strong prior to the estimate, as
two co-located photos leave the maps' split ambiguous pixel by pixel; that prior also
keeps it from correcting a global error, such as a diffuse map too dark overall (on the
held-out files one material's D error is mostly that). Six or seven numbers are fixed by
thousands of pixels under a weak prior, and do not change the maps' detail. With no prior
the global d/s split can still go wrong (validation: a metal whose highlight is clipped
got D 0.015 -> 0.175), hence ``shift_prior`` (benchmarks/RESULTS.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor
from tqdm import tqdm

from nfp.errors import ConfigError
from nfp.learn.inference import Estimate
from nfp.learn.model import MaterialModel
from nfp.learn.refinement import (
    CaptureFacts,
    Clock,
    Refinement,
    Refiner,
    data_term,
    level_targets,
    logit,
    measured_data,
    non_negative_int,
    positive_float,
)
from nfp.physics.svbrdf import SVBRDF
from nfp.registry import register

# the 7 shifts: d (3), r (1), s (3), added to the maps' logits
CHANNELS = {"diffuse": slice(0, 3), "roughness": slice(3, 4), "specular": slice(4, 7)}


@register("refiner", "scales")
class ScalesRefiner(Refiner):
    """Args: ``iterations`` and ``lr`` of Adam on the shifts; ``size``: the resolution
    of the fit (the photos area-downsampled to it); ``shift_prior``: weight of the squared
    shifts; ``maps``: the maps that get shifts (of diffuse, roughness, specular; the others
    keep theirs at 0); the rest: :class:`Refiner` (its per-map ``prior`` is not used: the
    maps' detail stays the estimate's)."""

    name = "scales"

    def __init__(self, iterations: int = 100, lr: float = 0.05, size: int = 128,
                 shift_prior: float = 0.03, time_s: float = 30.0, target: str = "raw",
                 saturation: float = 0.95, positions: str = "free",
                 position_sigma: Sequence[float] = (0.2, 0.2, 1.0),
                 position_prior: float = 0.0,
                 maps: Sequence[str] = ("diffuse", "specular")) -> None:
        if not isinstance(size, int) or size < 8:
            raise ConfigError(f"refiner.size must be an integer >= 8 px, got {size!r}")
        super().__init__(time_s, None, target, saturation, size, positions, position_sigma,
                         position_prior)
        unknown = sorted(set(maps) - set(CHANNELS))
        if unknown or not maps:
            raise ConfigError(f"refiner.maps must list some of {', '.join(CHANNELS)}, got "
                              f"{list(maps)!r}")
        self.free = torch.zeros(1, 7, 1, 1)  # 1: fitted
        for name in maps:
            self.free[:, CHANNELS[name]] = 1
        if not float(shift_prior) >= 0:
            raise ConfigError(f"refiner.shift_prior must be >= 0, got {shift_prior}")
        self.iterations = non_negative_int("iterations", iterations)
        self.lr, self.shift_prior = positive_float("lr", lr), float(shift_prior)

    def __call__(self, model: MaterialModel, near: Tensor, far: Tensor, facts: CaptureFacts,
                 est: Estimate) -> Refinement:
        clock = Clock(self.time_s)
        m0 = est.svbrdf
        full = self.targets(model, near, far, facts, est)
        height = m0.resolution[0]
        size = min(height, self.max_size)
        with torch.no_grad():
            small = m0 if size == height else m0.resize(size)
            logits = map_logits(small)
        tgt = level_targets(full, m0, size)
        shift = torch.zeros(1, 7, 1, 1, dtype=small.d.dtype, device=small.d.device,
                            requires_grad=True)
        moved = self.offsets(facts)
        opt = torch.optim.Adam([{"params": [shift]}, *self.position_groups(moved)], lr=self.lr)
        done, stopped = 0, "iterations"
        for _ in tqdm(range(self.iterations), desc="refine scales", unit="it", leave=False,
                      disable=None):
            if clock.over():
                stopped = "time"
                break
            loss = (data_term(apply_shift(small, shift * self.free.to(shift), logits), tgt, moved)
                    + self.shift_prior * shift.pow(2).sum() + self.position_term(moved))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            done += 1
        shift = shift.detach() * self.free.to(shift)
        with torch.no_grad():
            refined = apply_shift(m0, shift)
        level = self.report_size(height)
        report_tgt = tgt if tgt.size == level else level_targets(full, m0, level)
        d, r, s = shift[0, :3, 0, 0], shift[0, 3, 0, 0], shift[0, 4:, 0, 0]
        return self.finished(refined, {
            "refiner": self.name, "data_before": measured_data(m0, report_tgt, facts.moved),
            "data_after": measured_data(refined, report_tgt, moved), "data_px": report_tgt.size,
            "iterations": done, "stopped": stopped, "time_s": clock.elapsed,
            "shifts": {"diffuse": [round(float(v), 4) for v in d],
                       "roughness": round(float(r), 4),
                       "specular": [round(float(v), 4) for v in s]}}, moved)


def map_logits(m: SVBRDF) -> tuple[Tensor, Tensor, Tensor]:
    """The logits of ``m``'s d, r, s, as :func:`nfp.learn.refinement.to_params` takes them."""
    return logit(m.d), logit(m.r), logit(m.s)


def apply_shift(m: SVBRDF, shift: Tensor,
                logits: tuple[Tensor, Tensor, Tensor] | None = None) -> SVBRDF:
    """``m`` with ``shift`` ``(1, 7, 1, 1)`` added to the logits of d (3), r (1), s (3)
    (``logits``: those of ``m``, precomputed); the normals are ``m``'s. Map by map, so a
    large image needs no 9-channel copy of itself."""
    ld, lr, ls = map_logits(m) if logits is None else logits
    return SVBRDF(m.n, torch.sigmoid(ld + shift[:, CHANNELS["diffuse"]]),
                  torch.sigmoid(lr + shift[:, CHANNELS["roughness"]]),
                  torch.sigmoid(ls + shift[:, CHANNELS["specular"]]))
