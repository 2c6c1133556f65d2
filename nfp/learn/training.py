"""Lightning modules of the two-stage training (paper Sec. 4.1).

Stage 1 trains the denoiser (``stage=denoiser``: L1 to the clean captures) and the
predictor (``stage=predictor``: L1 on the maps, ideal captures as inputs and as the
non-denoised placeholders) separately. Stage 2 (``stage=joint``) fine-tunes both on
hand-held captures with L1 on the maps plus a rendering loss.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import lightning as L
import torch
import torch.nn.functional as F
from torch import Tensor

from nfp.errors import ConfigError, InputError, check_choice
from nfp.io import write_png
from nfp.io.viz import contact_sheet
from nfp.learn.model import MaterialModel
from nfp.physics.metrics import capture_rmse
from nfp.physics.render import hemisphere_positions, render, to_ldr
from nfp.physics.svbrdf import MAP_NAMES, NETWORK_CHANNELS, SVBRDF

STAGES = ("denoiser", "predictor", "joint")
MAP_SLICES = {"N": slice(0, 3), "D": slice(3, 6), "R": slice(6, 7), "S": slice(7, 10)}
MAP_SLICE_OF = dict(zip(MAP_NAMES, MAP_SLICES.values(), strict=True))  # "specular" -> 7:10


def channel_weights(map_weights: dict[str, float] | None) -> Tensor:
    """Per-channel weights ``(NETWORK_CHANNELS,)`` of the maps' L1 from per-map weights (others: 1).

    Raises:
        ConfigError: on an unknown map name or a negative weight.
    """
    weights = torch.ones(NETWORK_CHANNELS)
    for name, value in (map_weights or {}).items():
        check_choice("train.map_weights key", name, MAP_NAMES)
        if not value >= 0:
            raise ConfigError(f"train.map_weights.{name} must be >= 0, got {value}")
        weights[MAP_SLICE_OF[name]] = float(value)
    return weights


def map_rmse(pred: Tensor, target: Tensor) -> dict[str, Tensor]:
    """Per-map RMSE in [0, 1] space (CONVENTIONS section 6), mean over the batch.

    Args:
        pred, target: network-space SVBRDFs ``(B, 10, H, W)``.
    """
    p, t = SVBRDF.from_network(pred).to_network(), target  # renormalised normals
    out = {}
    for key, sl in MAP_SLICES.items():
        err = ((p[:, sl] - t[:, sl]) / 2) ** 2  # network space is 2x the [0, 1] space
        out[key] = err.flatten(1).mean(1).sqrt().mean()
    return out


@torch.no_grad()
def mean_baseline(train_set: Any, val_set: Any, n_train: int = 64) -> dict[str, float]:
    """Per-map RMSE on ``val_set`` of predicting the mean maps of ``n_train`` training samples."""
    n_train = min(n_train, len(train_set))
    mean = torch.stack([train_set[i]["maps"] for i in range(n_train)]).mean(0, keepdim=True)
    target = torch.stack([val_set[i]["maps"] for i in range(len(val_set))])
    return {k: float(v) for k, v in map_rmse(mean.expand_as(target), target).items()}


def rendering_loss(pred: Tensor, target: Tensor, n_views: int, gen: torch.Generator) -> Tensor:
    """L1 of log(x + 0.01) renders under random lights and views (Deschaintre et al. 2018).

    Each of ``n_views`` configurations draws the light and the camera independently on
    the upper hemisphere (polar angle up to 60 deg) at distance 2.414, per batch item.
    """
    a, b = SVBRDF.from_network(pred), SVBRDF.from_network(target)
    bsz = pred.shape[0]
    loss = pred.new_zeros(())
    for _ in range(n_views):
        light = hemisphere_positions(bsz, 2.414, 60.0, gen).to(pred)
        cam = hemisphere_positions(bsz, 2.414, 60.0, gen).to(pred)
        ra, rb = render(a, light, cam), render(b, light, cam)
        loss = loss + (torch.log(ra + 0.01) - torch.log(rb + 0.01)).abs().mean()
    return loss / n_views


def normal_angle_loss(pred: Tensor, target: Tensor) -> Tensor:
    """Mean 1 - cos of the angle between estimated and true normals.

    Network-space L1 on (n_x, n_y, n_z) is small for small bumps (a 10 deg tilt moves n_x
    by 0.17 and n_z by 0.015); the angle sees them in proportion (CONVENTIONS section 6
    scores normals by angle too).

    Args:
        pred, target: network-space SVBRDFs ``(B, 10, H, W)``.
    """
    cos = F.cosine_similarity(pred[:, 0:3], target[:, 0:3], dim=1, eps=1e-6)
    return (1 - cos).mean()


SATURATED_MARGIN = 8  # px: the ring a network puts around a clipped disc lies this close
SATURATED_REGIONS = ("near", "far_unclipped")  # train.saturated_region
# px: the diffuse halo a network draws around a smooth dielectric's clipped disc reaches
# about this far past its edge (d = 0.5, r = 0.15 at 256 px: MODEL_CARD.md, session 36)
HALO_MARGIN = 24


def clipped_region(near: Tensor, level: float, margin: int = SATURATED_MARGIN,
                   far: Tensor | None = None) -> Tensor:
    """1 on the pixels of a near capture ``(B, 3, H, W)`` whose RGB max reaches ``level``
    and on those within ``margin`` px of one (the max over a square), ``(B, 1, H, W)``;
    with ``far`` ``(B, 3, H, W)``, only where the far capture stays below ``level`` (the
    pixels whose lost near information the far photo still holds)."""
    clipped = (near.amax(1, keepdim=True) >= level).to(near.dtype)
    region = F.max_pool2d(clipped, 2 * margin + 1, stride=1, padding=margin)
    if far is None:
        return region
    return region * (far.amax(1, keepdim=True) < level).to(near.dtype)


def halo_region(near: Tensor, level: float, margin: int = HALO_MARGIN) -> Tensor:
    """1 on the ring of a near capture ``(B, 3, H, W)`` around its clipped highlight: within
    ``margin`` px of a pixel whose RGB max reaches ``level``, outside :func:`clipped_region`
    (the highlight and its :data:`SATURATED_MARGIN`), ``(B, 1, H, W)``. There the near photo
    is measured and mostly diffuse, and a network still draws its ring."""
    clipped = (near.amax(1, keepdim=True) >= level).to(near.dtype)
    grown = F.max_pool2d(clipped, 2 * margin + 1, stride=1, padding=margin)
    return grown - clipped_region(near, level)


def denoise_loss(near: Tensor, far: Tensor, batch: dict[str, Tensor],
                 samples: Tensor | None = None, relative: bool = False) -> Tensor:
    """L1 of denoised captures ``(B, 3, H, W)`` each to the batch's clean ones, over the
    samples where ``samples`` ``(B,)`` is 1 (all by default; 0 when there are none).

    Args:
        relative: each image's L1 over its clean image's mean: the far capture, about
            (h_F / h_N)^2 darker, counts as much as the near one.
    """
    per = []
    for got, key in ((near, "near"), (far, "far")):
        err = (got - batch[key]).abs().flatten(1).mean(1)
        per.append(err / batch[key].flatten(1).mean(1).clamp_min(1e-3) if relative else err)
    total = per[0] + per[1]
    if samples is None:
        return total.mean()
    return (total * samples).sum() / samples.sum().clamp_min(1)


class BudgetCosine(torch.optim.lr_scheduler.LRScheduler):
    """Cosine from each group's initial lr to its ``lr_min``, over whichever ends first:
    ``max_steps`` optimiser steps, or ``budget_s`` seconds of this fit.

    The progress is ``p = p0 + (1 - p0) max((step - s0) / (max_steps - s0), t / budget_s)``,
    never decreasing, and ``lr = lr_min + (lr0 - lr_min) (1 + cos(pi p)) / 2``; ``t`` counts
    from :meth:`start_clock`, and ``p0``, ``s0`` are the progress and step then (0, or a
    resumed run's): a resumed run fits the rest of its schedule into its remaining steps
    and its own budget (``max_steps``, ``lr_min`` and the budget are the resumed command's,
    not the checkpoint's). A time-budgeted run so ends at the bottom of its schedule however
    fast the machine is (a fixed step count either overshoots the budget, stopping at a high
    lr, or leaves it unused). Without a budget it is the closed form of
    ``CosineAnnealingLR``. With one, the lr depends on the machine's speed, as the step
    where the budget stops a run always did.

    Args:
        lr_min: each parameter group's floor.
        clock: seconds (monotonic); tests pass a fake one, distributed runs rank 0's.
    """

    NOT_STATE = ("optimizer", "max_steps", "lr_min", "budget_s", "clock", "_p0", "_s0", "_t0")

    def __init__(self, optimizer: torch.optim.Optimizer, max_steps: int,
                 lr_min: Sequence[float], budget_s: float | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if budget_s is not None and budget_s <= 0:
            raise ConfigError(f"train.max_minutes must be positive, got {budget_s / 60:g}")
        if len(lr_min) != len(optimizer.param_groups):
            raise ValueError(f"lr_min: {len(lr_min)} values for "
                             f"{len(optimizer.param_groups)} parameter groups")
        self.max_steps, self.lr_min, self.budget_s = max(1, int(max_steps)), list(lr_min), budget_s
        self.progress, self.bound = 0.0, "steps"  # the limit that drove the last step
        self.clock = clock
        self.start_clock()
        super().__init__(optimizer)

    def start_clock(self) -> None:
        """The rest of the schedule runs from now: from the progress and step reached."""
        step = max(0, getattr(self, "last_epoch", 0))  # unset before the base class's set-up
        self._p0, self._s0, self._t0 = self.progress, step, self.clock()

    def get_lr(self) -> list[float]:
        rest = (self.last_epoch - self._s0) / max(1, self.max_steps - self._s0)
        self.bound = "steps"
        if self.budget_s:
            by_time = (self.clock() - self._t0) / self.budget_s
            if by_time > rest:
                rest, self.bound = by_time, "time"
        p = self._p0 + (1 - self._p0) * rest
        self.progress = min(1.0, max(self.progress, p))
        f = (1 + math.cos(math.pi * self.progress)) / 2
        return [low + (base - low) * f for base, low in zip(self.base_lrs, self.lr_min,
                                                             strict=True)]

    @property
    def spent(self) -> bool:
        """Whether the time budget has ended the schedule (its last lr is ``lr_min``)."""
        return self.bound == "time" and self.progress >= 1.0

    def seconds_left(self) -> float | None:
        """Seconds of this fit's time budget left (``None``: no budget)."""
        if not self.budget_s:
            return None
        return max(0.0, self.budget_s - (self.clock() - self._t0))

    def state_dict(self) -> dict[str, Any]:
        """Numbers and lists only (checkpoints load with ``weights_only=True``); the limits
        are the resumed command's, and the clock restarts with the resumed fit."""
        return {k: v for k, v in self.__dict__.items() if k not in self.NOT_STATE}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        super().load_state_dict(state_dict)
        if "progress" not in state_dict:  # a run checkpointed with CosineAnnealingLR
            self.progress = min(1.0, self.last_epoch / self.max_steps)


STAGE_PARTS = {"denoiser": ("denoiser",), "predictor": ("predictor",),
               "joint": ("denoiser", "predictor")}  # what each stage trains, in order
GROWN = "grown"  # the optimiser group of the blocks train.init.grow added


def checkpoint_weights(path: str | Path, model: MaterialModel,
                       average: bool = True) -> MaterialModel:
    """Load a training checkpoint's weights into ``model`` (its architecture) in place:
    the EMA average where the run kept one (what its validation saw and its bundle holds),
    or the live weights with ``average=False``.

    Raises:
        InputError: naming the file: not a checkpoint of this architecture.
    """
    path = Path(path)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
        state = {k.removeprefix("model."): v for k, v in ckpt["state_dict"].items()}
        missing, unexpected = model.load_state_dict(state, strict=False)
        if missing or unexpected:
            raise ValueError(f"{len(missing)} weights missing, {len(unexpected)} unexpected "
                             f"(e.g. {(missing or unexpected)[0]})")
        if average and ckpt.get("ema"):
            parts = STAGE_PARTS[ckpt["hyper_parameters"]["stage"]]
            params = [p for part in parts for p in getattr(model, part).parameters()]
            if len(params) != len(ckpt["ema"]):
                raise ValueError(f"{len(ckpt['ema'])} averaged tensors for {len(params)} "
                                 "parameters")
            with torch.no_grad():
                for p, avg in zip(params, ckpt["ema"], strict=True):
                    p.copy_(avg)
    except (OSError, KeyError, RuntimeError, ValueError, TypeError) as err:
        reason = str(err).strip().splitlines()[0][:200]  # one line, not a key listing
        raise InputError(path, f"is not a training checkpoint of this model: {reason}") from None
    return model


class NfpModule(L.LightningModule):
    """One training stage of a :class:`MaterialModel`.

    Args:
        model: the estimator; only the parts of the stage are optimised. It is put in
            channels-last memory format, in place.
        stage: ``denoiser``, ``predictor`` or ``joint``.
        lr, lr_min: cosine schedule from ``lr`` to ``lr_min`` over ``max_steps``, or over
            ``budget_s`` seconds of fitting where that ends first (:class:`BudgetCosine`).
        render_weight, render_views: rendering-loss weight and views (joint stage).
        denoise_weight: joint stage: weight of the denoiser's L1 to the clean captures,
            which keeps its output an image (0: the maps' losses alone steer it).
        clean_weight: joint stage: the same L1, relative to each image's mean, on the
            samples whose inputs are clean (``data.clean_fraction``) only: the denoiser
            learns to leave clean captures clean and stays free on hand-held ones.
        saturated_weight: predictor and joint stages: weight of the maps' L1 under the
            input near capture's clipped highlight (:func:`clipped_region` at the relation's
            ``clip_level``; 1: as elsewhere). Not M_R: that also flags the gained far image,
            most of a glossy sample.
        saturated_region: ``near``: all of that highlight; ``far_unclipped``: only where
            the input far capture is not clipped too (where neither photo holds the maps,
            the weight would sharpen a guess).
        halo_weight, halo_margin: predictor and joint stages: weight of the maps' L1 on the
            ring :func:`halo_region` of ``halo_margin`` px around that highlight (1: as
            elsewhere).
        normal_weight: predictor and joint stages: weight of :func:`normal_angle_loss`.
        map_weights: per-map weights of the maps' L1 (``{"specular": 2.0}``; others 1).
        stage1_render_weight: predictor stage: weight of the rendering loss (the paper
            uses it in the joint stage only).
        part_lr: each network's lr and lr_min as a multiple of ``lr`` and ``lr_min``
            (``{"predictor": 2.0}``; others 1); key ``grown``: that of the ``grown`` ones.
        grown: names (``predictor.…``) of the parameters of NAFBlocks added to a shipped
            network (``train.init.grow``): their own optimiser group and lr.
        ema: decay of an exponential moving average of the trained weights (0: none);
            validation and the exported bundle use the average.
        grid_dir: where validation image grids are written.
    """

    def __init__(self, model: MaterialModel, stage: str, lr: float, lr_min: float,
                 max_steps: int, render_weight: float = 1.0, render_views: int = 3,
                 denoise_weight: float = 0.0, clean_weight: float = 0.0,
                 saturated_weight: float = 1.0, saturated_region: str = "near",
                 halo_weight: float = 1.0, halo_margin: int = HALO_MARGIN,
                 normal_weight: float = 0.0,
                 map_weights: dict[str, float] | None = None,
                 stage1_render_weight: float = 0.0, ema: float = 0.0,
                 grid_dir: str | None = None, seed: int = 0,
                 budget_s: float | None = None,
                 part_lr: dict[str, float] | None = None,
                 grown: list[str] | None = None) -> None:
        super().__init__()
        check_choice("stage", stage, STAGES)
        check_choice("train.saturated_region", saturated_region, SATURATED_REGIONS)
        if not 0.0 <= ema < 1.0:
            raise ConfigError(f"train.ema must be in [0, 1), got {ema}")
        for name, value in (("denoise_weight", denoise_weight), ("clean_weight", clean_weight),
                            ("saturated_weight", saturated_weight),
                            ("halo_weight", halo_weight)):
            if not value >= 0:
                raise ConfigError(f"train.{name} must be >= 0, got {value}")
        if not isinstance(halo_margin, int) or halo_margin <= SATURATED_MARGIN:
            raise ConfigError(f"train.halo_margin must be an integer > {SATURATED_MARGIN} px "
                              f"(the highlight's own margin), got {halo_margin!r}")
        for part, value in (part_lr or {}).items():
            check_choice("train.part_lr key", part, (*STAGE_PARTS["joint"], GROWN))
            if not value > 0:
                raise ConfigError(f"train.part_lr.{part} must be > 0, got {value}")
        self.save_hyperparameters(ignore=["model"])
        # Channels-last weights make every convolution's output channels-last: the CPU's
        # oneDNN kernels and LayerNorm2d then run without layout copies (the recipe's joint
        # step, 4 x 256 px on one thread: 6.0 -> 4.3 s; benchmarks/README.md).
        self.model = model.to(memory_format=torch.channels_last)
        self.register_buffer("_channel_weights", channel_weights(map_weights)[None, :, None, None],
                             persistent=False)
        self._render_gen = torch.Generator().manual_seed(seed)
        # Freeze what the stage does not train (DDP requires every trainable parameter
        # to receive a gradient).
        trainable = {id(p) for p in self.trainable()}
        for p in self.model.parameters():
            p.requires_grad_(id(p) in trainable)
        self._ema: list[Tensor] = [p.detach().clone() for p in self.trainable()] if ema else []
        self._live: list[Tensor] = []  # the live weights while the average is swapped in
        self._earlier_fit_s, self._fit_t0 = 0.0, time.monotonic()  # fit time over resumes

    # ---- EMA ---------------------------------------------------------------------------
    def on_train_batch_end(self, outputs: Any, batch: Any, batch_idx: int) -> None:
        if self._ema:
            with torch.no_grad():
                params = self.trainable()
                for avg, p in zip(self._ema, params, strict=True):
                    avg.lerp_(p.detach().to(avg.device), 1 - self.hparams.ema)

    def swap_ema(self) -> None:
        """Exchange the live weights and their average (a second call swaps back)."""
        if not self._ema:
            return
        with torch.no_grad():
            for avg, p in zip(self._ema, self.trainable(), strict=True):
                live = p.detach().clone()
                p.copy_(avg)
                avg.copy_(live)

    def on_validation_epoch_start(self) -> None:
        if not self.trainer.sanity_checking:
            self.swap_ema()

    def on_validation_epoch_end(self) -> None:
        if not self.trainer.sanity_checking:
            self.swap_ema()

    def fit_seconds(self) -> float:
        """Seconds of fitting to this point, over every fit of the run (resumes included)."""
        return self._earlier_fit_s + time.monotonic() - self._fit_t0

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint["fit_seconds"] = self.fit_seconds()
        if self._ema:
            checkpoint["ema"] = [t.cpu() for t in self._ema]

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        # before Lightning restores the optimiser, whose own error would be a traceback
        want = [name for name, _ in self.groups()]
        for state in checkpoint.get("optimizer_states", []):
            held = [g.get("name", "?") for g in state["param_groups"]]
            if held != want:
                raise ConfigError(f"the resumed checkpoint's optimiser holds the groups {held}, "
                                  f"this run trains {want}: resume with the stage and nfp "
                                  "version that started it, or train into a new hydra.run.dir")
        self._earlier_fit_s = float(checkpoint.get("fit_seconds", 0.0))
        if self._ema and "ema" in checkpoint:
            self._ema = [t.to(self._ema[0].device) for t in checkpoint["ema"]]

    def on_fit_start(self) -> None:
        self._ema = [t.to(self.device) for t in self._ema]

    def on_train_start(self) -> None:  # after a resumed run's scheduler state is restored
        sched = self.schedule()
        if self.trainer.world_size > 1 and sched.budget_s:
            # one clock, rank 0's, so that every rank steps with the same lr
            strategy = self.trainer.strategy
            sched.clock = lambda: strategy.broadcast(time.monotonic(), src=0)
        sched.start_clock()
        self._fit_t0 = time.monotonic()

    def schedule(self) -> BudgetCosine:
        return self.lr_schedulers()  # type: ignore[return-value]

    # ---- optimisation ----------------------------------------------------------------
    def parts(self) -> list[tuple[str, list[torch.nn.Parameter]]]:
        """``(network, its parameters)`` of each network the stage trains that has any."""
        return [(part, params) for part in STAGE_PARTS[self.hparams.stage]
                if (params := list(getattr(self.model, part).parameters()))]

    def trainable(self) -> list[torch.nn.Parameter]:
        return [p for _, params in self.parts() for p in params]

    def groups(self) -> list[tuple[str, list[torch.nn.Parameter]]]:
        """Optimiser groups: one per trained network, its ``grown`` blocks apart."""
        named = dict(self.model.named_parameters())
        new = {id(named[n]) for n in self.hparams.grown or ()}
        groups = [(part, [p for p in params if id(p) not in new]) for part, params in self.parts()]
        groups.append((GROWN, [p for p in self.trainable() if id(p) in new]))
        return [(name, params) for name, params in groups if params]

    def configure_optimizers(self) -> dict[str, Any]:
        part_lr = self.hparams.part_lr or {}
        groups = [(name, params, part_lr.get(name, 1.0)) for name, params in self.groups()]
        if not groups:
            raise ConfigError(f"stage={self.hparams.stage} has nothing to train "
                              "(is the denoiser 'none'?)")
        # named groups: the lr log's columns (lr-Adam/denoiser) and train_summary's lr_end
        opt = torch.optim.Adam([{"params": p, "lr": self.hparams.lr * k, "name": part}
                                for part, p, k in groups])
        sched = BudgetCosine(opt, self.hparams.max_steps,
                             [self.hparams.lr_min * k for *_, k in groups], self.hparams.budget_s)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}

    # ---- steps -----------------------------------------------------------------------
    def _forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, Tensor]]:
        stage = self.hparams.stage
        if stage == "denoiser":
            near, far = self.model.denoiser(batch["noisy_near"], batch["noisy_far"])
            return denoise_loss(near, far, batch), {"near": near, "far": far}
        if stage == "predictor":
            out = self.model(batch["near"], batch["far"], denoise=False, crop=batch.get("crop"))
        else:
            out = self.model(batch["noisy_near"], batch["noisy_far"], crop=batch.get("crop"))
        weights = self._channel_weights
        clean = stage == "predictor"  # the captures the network saw
        raw_near, level = batch["near" if clean else "noisy_near"], self.model.relation.clip_level
        if self.hparams.saturated_weight != 1:
            raw_far = (batch["far" if clean else "noisy_far"]
                       if self.hparams.saturated_region == "far_unclipped" else None)
            region = clipped_region(raw_near, level, far=raw_far)
            weights = weights * (1 + (self.hparams.saturated_weight - 1) * region)
        if self.hparams.halo_weight != 1:
            ring = halo_region(raw_near, level, self.hparams.halo_margin)
            weights = weights * (1 + (self.hparams.halo_weight - 1) * ring)
        loss = ((out.svbrdf - batch["maps"]).abs() * weights).mean()
        extras = {"svbrdf": out.svbrdf, "near": out.near, "far": out.far}
        if self.hparams.normal_weight > 0:
            nl = normal_angle_loss(out.svbrdf, batch["maps"])
            extras["normal_loss"] = nl
            loss = loss + self.hparams.normal_weight * nl
        render_weight = (self.hparams.render_weight if stage == "joint"
                         else self.hparams.stage1_render_weight)
        if render_weight > 0:
            rl = rendering_loss(out.svbrdf, batch["maps"], self.hparams.render_views,
                                self._render_gen)
            extras["render_loss"] = rl
            loss = loss + render_weight * rl
        if stage == "joint" and self.hparams.denoise_weight > 0:
            dl = denoise_loss(out.near, out.far, batch)
            extras["denoise_loss"] = dl
            loss = loss + self.hparams.denoise_weight * dl
        if stage == "joint" and self.hparams.clean_weight > 0:
            cl = denoise_loss(out.near, out.far, batch, batch["clean"], relative=True)
            extras["clean_loss"] = cl
            loss = loss + self.hparams.clean_weight * cl
        return loss, extras

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        loss, extras = self._forward(batch)
        self.log("train/loss", loss, prog_bar=True, batch_size=len(batch["maps"]))
        for key in ("render_loss", "denoise_loss", "clean_loss", "normal_loss"):
            if key in extras:
                self.log(f"train/{key}", extras[key], batch_size=len(batch["maps"]))
        return loss

    def validation_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        loss, extras = self._forward(batch)
        bsz = len(batch["maps"])
        self.log("val/loss", loss, prog_bar=True, batch_size=bsz, sync_dist=True)
        if "svbrdf" in extras:
            for key, value in map_rmse(extras["svbrdf"], batch["maps"]).items():
                self.log(f"val/rmse_{key}", value, batch_size=bsz, sync_dist=True)
        else:
            # against the noisy inputs' own error: below it, the denoiser helps
            for key, (near, far) in {"denoise": (extras["near"], extras["far"]),
                                     "noisy": (batch["noisy_near"], batch["noisy_far"])}.items():
                rmse = capture_rmse(near, far, batch["near"], batch["far"])
                self.log(f"val/{key}_rmse", rmse, batch_size=bsz, sync_dist=True)
        if batch_idx == 0 and self.hparams.grid_dir and self.trainer.is_global_zero:
            self._save_grid(batch, extras)

    def _save_grid(self, batch: dict[str, Tensor], extras: dict[str, Tensor]) -> None:
        rows = []
        for i in range(min(4, len(batch["maps"]))):
            gt = SVBRDF.from_network(batch["maps"][i : i + 1])
            shown = "" if self.hparams.stage == "predictor" else "noisy_"  # what the stage feeds
            row = [("near in", to_ldr(batch[f"{shown}near"][i])),
                   ("far in", to_ldr(batch[f"{shown}far"][i]))]
            if "svbrdf" in extras:
                est = SVBRDF.from_network(extras["svbrdf"][i : i + 1].detach().float())
                for label, g, e in (("normal", (gt.n + 1) / 2, (est.n + 1) / 2),
                                    ("diffuse", gt.d, est.d), ("roughness", gt.r, est.r),
                                    ("specular", gt.s, est.s)):
                    row += [(f"{label} GT", g), (f"{label} est.", e)]
            else:
                row += [("near denoised", to_ldr(extras["near"][i].detach().float())),
                        ("far denoised", to_ldr(extras["far"][i].detach().float())),
                        ("far clean", to_ldr(batch["far"][i]))]
            rows.append(row)
        path = Path(self.hparams.grid_dir) / f"val_step{self.global_step:07d}.png"
        write_png(path, contact_sheet(rows, tile=128), bits=8)
