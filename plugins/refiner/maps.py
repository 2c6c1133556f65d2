"""``refiner=maps``: MAP optimisation of the four maps, starting from the estimate.

Adam on a correction ``delta`` of the unconstrained maps (:func:`nfp.refine.to_params`),
coarse to fine: level k optimises ``delta`` at ``pyramid[k]`` px (the start and the
targets area-downsampled to it), and the next level starts from it upsampled. Loss: the
capture-model data term plus the per-map prior to the estimate
(:mod:`nfp.refine`). Images larger than ``max_size`` are refined at ``max_size`` and the
correction is upsampled onto the full-resolution estimate, so the network's fine detail
stays and memory is set by ``max_size``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from types import MappingProxyType

import torch
import torch.nn.functional as F
from torch import Tensor
from tqdm import tqdm

from nfp.learn.inference import Estimate
from nfp.learn.model import MaterialModel
from nfp.learn.refinement import (
    CaptureFacts,
    Clock,
    Refinement,
    Refiner,
    data_term,
    from_params,
    level_targets,
    measured_data,
    positive_float,
    positive_ints,
    prior_term,
    pyramid,
    to_params,
)
from nfp.physics.svbrdf import SVBRDF
from nfp.registry import register

ROWS_PER_CHUNK = 512  # full-resolution rows assembled at a time (bounds memory at 4096 px)


@register("refiner", "maps")
class MapsRefiner(Refiner):
    """Args: ``iterations`` per pyramid level, coarse to fine (its length is the number
    of levels); ``lr`` of Adam in the unconstrained space; the rest: :class:`Refiner`."""

    name = "maps"
    # Tuned on validation for the session-12 default (benchmarks/RESULTS.md, session 18):
    # with weaker normal and specular priors the fit tilts a metal's normals to explain its
    # highlight; roughness 10 -> 1 for the session-31 default (session 32). As in
    # conf/refiner/maps.yaml (a test checks they agree).
    default_prior = MappingProxyType(
        {"normal": 10.0, "diffuse": 10.0, "roughness": 1.0, "specular": 10.0})

    def __init__(self, iterations: Sequence[int] = (100, 60, 30), lr: float = 0.01,
                 time_s: float = 20.0, prior: Mapping[str, float] | None = None,
                 target: str = "raw", saturation: float = 0.95, max_size: int = 512,
                 positions: str = "free", position_sigma: Sequence[float] = (0.2, 0.2, 1.0),
                 position_prior: float = 0.0) -> None:
        super().__init__(time_s, prior, target, saturation, max_size, positions,
                         position_sigma, position_prior)
        self.iterations = positive_ints("iterations", iterations)
        self.lr = positive_float("lr", lr)

    def __call__(self, model: MaterialModel, near: Tensor, far: Tensor, facts: CaptureFacts,
                 est: Estimate) -> Refinement:
        clock = Clock(self.time_s)
        m0 = est.svbrdf
        full = self.targets(model, near, far, facts, est)
        height = m0.resolution[0]
        sizes = pyramid(min(height, self.max_size), len(self.iterations))
        delta, tgt, done, stopped = None, None, 0, "iterations"
        moved = self.offsets(facts)
        with tqdm(total=sum(self.iterations), desc="refine maps", unit="it", leave=False,
                  disable=None) as bar:
            for size, iters in zip(sizes, self.iterations, strict=True):
                if clock.over():
                    stopped = "time"
                    break
                with torch.no_grad():
                    u0 = to_params(m0 if size == height else m0.resize(size))
                    x0 = from_params(u0).to_network()  # prior anchor: exactly the start
                tgt = level_targets(full, m0, size)
                delta = (torch.zeros_like(u0) if delta is None else
                         F.interpolate(delta.detach(), size=(size, size), mode="bilinear",
                                       align_corners=True)).requires_grad_(True)
                opt = torch.optim.Adam([{"params": [delta]}, *self.position_groups(moved)],
                                       lr=self.lr)
                for _ in range(iters):
                    if clock.over():
                        stopped = "time"
                        break
                    m = from_params(u0 + delta)
                    loss = (data_term(m, tgt, moved) + prior_term(m.to_network(), x0, self.prior)
                            + self.position_term(moved))
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    opt.step()
                    done += 1
                    bar.update()
                if stopped == "time":
                    break
        refined = m0 if delta is None else apply_correction(m0, delta.detach())
        level = self.report_size(height)
        if tgt is None or tgt.size != level:  # stopped early, or refined at another size
            tgt = level_targets(full, m0, level)
        return self.finished(refined, {
            "refiner": self.name, "data_before": measured_data(m0, tgt, facts.moved),
            "data_after": measured_data(refined, tgt, moved), "data_px": tgt.size,
            "iterations": done, "levels": sizes, "stopped": stopped,
            "time_s": clock.elapsed}, moved)


@torch.no_grad()
def apply_correction(m0: SVBRDF, delta: Tensor) -> SVBRDF:
    """``from_params(to_params(m0) + delta)`` at ``m0``'s resolution, ``delta`` ``(B, 9, h, w)``
    bilinearly upsampled to it ``ROWS_PER_CHUNK`` rows at a time."""
    b, height, width = m0.shape
    if delta.shape[-1] == width and delta.shape[-2] == height:
        return from_params(to_params(m0) + delta)
    out = SVBRDF(*(torch.empty_like(t) for t in (m0.n, m0.d, m0.r, m0.s)))
    xs = torch.linspace(-1, 1, width, dtype=delta.dtype, device=delta.device)
    for top in range(0, height, ROWS_PER_CHUNK):
        rows = slice(top, min(top + ROWS_PER_CHUNK, height))
        ys = torch.linspace(-1, 1, height, dtype=delta.dtype, device=delta.device)[rows]
        grid = torch.stack(torch.meshgrid(ys, xs, indexing="ij")[::-1], dim=-1)
        part = F.grid_sample(delta, grid[None].expand(b, -1, -1, -1), mode="bilinear",
                             align_corners=True)
        band = SVBRDF(*(t[..., rows, :] for t in (m0.n, m0.d, m0.r, m0.s)))
        piece = from_params(to_params(band) + part)
        for dst, src in zip((out.n, out.d, out.r, out.s), (piece.n, piece.d, piece.r, piece.s),
                            strict=True):
            dst[..., rows, :] = src
    return out
