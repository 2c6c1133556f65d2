"""``task=train``: one training stage with Lightning, then an exported inference bundle."""

from __future__ import annotations

import csv
import hashlib
import json
import logging
import signal
import time
import warnings
from datetime import timedelta
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.callbacks import (
    Callback,
    LearningRateMonitor,
    ModelCheckpoint,
    TQDMProgressBar,
)
from lightning.pytorch.loggers import CSVLogger
from lightning.pytorch.loggers.csv_logs import ExperimentWriter
from omegaconf import DictConfig, OmegaConf

from nfp import registry
from nfp.errors import ConfigError, InputError, NfpError
from nfp.io import atomic_write
from nfp.io.records import write_json
from nfp.learn.allocator import keep_freed_memory
from nfp.learn.data import NfpDataModule
from nfp.learn.model import (
    WEIGHTS_FILE,
    MaterialModel,
    build_model,
    bundle_folder,
    checkpoint_path,
    is_bundle,
    load_state_grown,
    load_state_strict,
    read_state_dict,
    save_bundle,
)
from nfp.learn.training import HALO_MARGIN, BudgetCosine, NfpModule, mean_baseline
from nfp.registry import register

log = logging.getLogger("nfp.train")
STAGE_LR = {"denoiser": 5e-4, "predictor": 5e-4, "joint": 1e-4}


def weights_file(path: str | Path) -> Path:
    """The file ``train.init`` reads for ``path``: a bundle's (a folder, or a shipped model's
    name such as ``default``) weights, or a Lightning ``.ckpt`` itself."""
    path = checkpoint_path(str(path))
    return bundle_folder(path) / WEIGHTS_FILE if is_bundle(path) else path


def digest(path: Path) -> str:
    """The first 12 hex digits of the SHA-256 of a file: which weights a name such as
    ``default`` stood for when a run started from it (the shipped model changes)."""
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:12]


def component_state(path: Path, component: str) -> dict[str, torch.Tensor]:
    """The ``denoiser`` or ``predictor`` weights in a bundle's weights file or a Lightning
    ``.ckpt`` (``path`` from :func:`weights_file`)."""
    state = read_state_dict(path)
    for prefix in (f"model.{component}.", f"{component}."):
        picked = {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}
        if picked:
            return picked
    raise InputError(path, f"holds no {component} weights")


def initialise(model: MaterialModel, init: DictConfig) -> tuple[list[str], list[str]]:
    """Load stage-1 weights named in ``train.init`` (explicitly, component by component).

    Returns what was loaded (lines for the log and the bundle: ``predictor <- default
    (sha256 0123456789ab)``, the digest of the file read) and, with ``train.init.grow``, the
    names of the parameters of the NAFBlocks the weights lacked (``predictor.…``).
    """
    loaded, grown = [], []
    for component in ("denoiser", "predictor"):
        path = init.get(component)
        if not path:
            continue
        target = getattr(model, component)
        file = weights_file(path)  # a name such as default, resolved once
        state = component_state(file, component)
        source = f"{component} <- {path} (sha256 {digest(file)}"
        if init.get("grow"):
            added = load_state_grown(target, state, path)
            grown += [f"{component}.{name}" for name in added]
            blocks = sum(name.endswith(".beta") for name in added)  # one beta per NAFBlock
            loaded.append(source + (f", +{blocks} NAFBlocks)" if added else ")"))
        else:
            load_state_strict(target, state, path)
            loaded.append(source + ")")
    return loaded, grown


def without_untrained_denoiser(model: MaterialModel) -> None:
    """A predictor-stage bundle runs no denoiser: its denoiser was never trained (stage 1
    feeds ideal captures), and a random one would only corrupt the inputs."""
    model.denoiser = registry.build("denoiser", {"name": "none"})
    model.config = {**model.config, "denoiser": {"name": "none"}}


def fingerprint(model: torch.nn.Module) -> list[float]:
    """Sum and absolute sum of all weights (float64): equal weights, equal fingerprints."""
    flat = torch.cat([p.detach().double().flatten() for p in model.parameters()])
    return [float(flat.sum()), float(flat.abs().sum())]


class TrainingInterrupted(NfpError):
    """SIGINT/SIGTERM during training: a resumable checkpoint was saved."""

    def __init__(self, signum: int, ckpt: Path) -> None:
        self.exit_code = 128 + signum  # the shell's convention for a signal's death
        super().__init__(f"training stopped by {signal.Signals(signum).name}; resume with the "
                         f"same command plus train.resume=true (checkpoint: {ckpt})")


class StopOnSignal(Callback):
    """On SIGINT/SIGTERM, finish the current step, save ``last.ckpt`` and stop with
    :class:`TrainingInterrupted` (a scheduler sees a failure, the run can be resumed).
    When the time budget has ended the lr schedule (:attr:`BudgetCosine.spent`), save
    ``last.ckpt`` and stop normally (the run is then exported like a finished one, and can
    be resumed with a larger budget). The schedule's clock is the one: a clock of its own
    could stop the run a step before the schedule reached its end."""

    def __init__(self, ckpt: Path) -> None:
        self.ckpt, self.signum = ckpt, 0
        self._previous: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:
        if self.signum:  # a second signal: stop now
            raise KeyboardInterrupt
        self.signum = signum

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        # After Lightning has installed its own handlers (at fit start), which they replace:
        # Lightning's SIGTERM handler ends the fit with exit status 0 and no checkpoint.
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handler)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self.restore()

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}

    def on_train_batch_end(self, trainer: L.Trainer, *args: Any) -> None:
        # Every rank of a distributed run stops at the same step (saving is collective):
        # a signal to one of them, or one rank's schedule at its end, stops them all.
        strategy = trainer.strategy
        signalled = strategy.reduce_boolean_decision(bool(self.signum), all=False)
        if signalled:
            self.signum = self.signum or signal.SIGTERM
            # the full state (optimiser, loops) to resume from, said explicitly: Lightning
            # logs "weights_only was not set" otherwise (loading stays weights_only)
            trainer.save_checkpoint(self.ckpt, weights_only=False)
            for logger in trainer.loggers:  # the rows logged so far reach metrics.csv
                logger.save()
            self.restore()
            raise TrainingInterrupted(self.signum, self.ckpt)
        over = any(sched.spent for sched in budget_schedules(trainer))
        if strategy.reduce_boolean_decision(over, all=False):
            log.info("train.max_minutes reached at step %d: stopping", trainer.global_step)
            trainer.save_checkpoint(self.ckpt, weights_only=False)
            trainer.should_stop = True


def budget_schedules(trainer: L.Trainer) -> list[BudgetCosine]:
    """The trainer's :class:`BudgetCosine` schedules (none before the fit sets them up)."""
    return [c.scheduler for c in trainer.lr_scheduler_configs
            if isinstance(c.scheduler, BudgetCosine)]


class StepProgressBar(TQDMProgressBar):
    """Lightning's bar, counting the run's optimiser steps out of ``max_steps``: one total,
    rate and ETA for the whole run, a resumed one too. (Lightning's counts an epoch's
    batches; a run resumed mid-epoch gets no total, then a second epoch for the rest.)
    Under a time budget it also shows the budget's time left (``budget left``): the run
    ends then if its steps take longer, so the steps' ETA would overstate the run."""

    def get_metrics(self, trainer: L.Trainer, pl_module: L.LightningModule) -> dict[str, Any]:
        items = super().get_metrics(trainer, pl_module)
        for sched in budget_schedules(trainer):
            left = sched.seconds_left()
            if left is not None:
                items["budget left"] = str(timedelta(seconds=round(left)))
        return items

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        super().on_train_start(trainer, pl_module)
        self._restart(trainer)

    def on_train_epoch_start(self, trainer: L.Trainer, *args: Any) -> None:
        super().on_train_epoch_start(trainer, *args)
        self._restart(trainer)

    def on_train_batch_end(self, trainer: L.Trainer, *args: Any) -> None:
        super().on_train_batch_end(trainer, *args)
        step, bar = trainer.global_step, self.train_progress_bar
        if self.refresh_rate and (step % self.refresh_rate == 0 or step == bar.total):
            bar.n = step
            bar.refresh()

    def _restart(self, trainer: L.Trainer) -> None:
        bar = self.train_progress_bar
        bar.reset(total=trainer.max_steps)
        bar.initial = bar.n = trainer.global_step  # the rate counts this fit's steps
        bar.set_description(f"Epoch {trainer.current_epoch}")


class _AppendingWriter(ExperimentWriter):
    def _check_log_dir_exists(self) -> None:
        """Keep an existing ``metrics.csv`` (Lightning's writer deletes it) and its columns:
        a resumed run that first logs fewer keys (training rows before a validation) would
        otherwise rewrite the file with only those and fail on the earlier rows."""
        if self._fs.isfile(self.metrics_file_path):
            with open(self.metrics_file_path, newline="") as f:
                self.metrics_keys = next(csv.reader(f), [])

    def _rewrite_with_new_header(self, fieldnames: list[str]) -> None:
        """Lightning's rewrite (for new columns), atomically: a failure keeps the file."""
        with open(self.metrics_file_path, newline="") as f:
            rows = list(csv.DictReader(f))
        with atomic_write(self.metrics_file_path) as tmp, tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fieldnames)
            writer.writeheader()
            writer.writerows(rows)


class AppendingCSVLogger(CSVLogger):
    """A CSV logger that appends to an existing ``metrics.csv``: a resumed run keeps the
    rows of the interrupted one."""

    @property
    def experiment(self) -> ExperimentWriter:
        if self._experiment is None:
            self._fs.makedirs(self.root_dir, exist_ok=True)
            self._experiment = _AppendingWriter(log_dir=self.log_dir)
        return self._experiment


def budget_seconds(cfg: DictConfig) -> float | None:
    """``train.max_minutes`` in seconds (``None``: no time budget)."""
    minutes = cfg.train.get("max_minutes")
    return float(minutes) * 60 if minutes else None


def make_trainer(cfg: DictConfig, out_dir: Path) -> tuple[L.Trainer, ModelCheckpoint]:
    # No version counter: last.ckpt is always the newest. With one, a run resumed from a
    # last.ckpt that StopOnSignal wrote (a signal or the budget before the first periodic
    # checkpoint) saved its later checkpoints as last-v1.ckpt, and a second resume went back.
    ckpt = ModelCheckpoint(dirpath=out_dir / "checkpoints", save_last=True, save_top_k=-1,
                           every_n_train_steps=int(cfg.train.ckpt_every),
                           filename="step{step:07d}", auto_insert_metric_name=False,
                           enable_version_counter=False)
    options = OmegaConf.to_container(cfg.trainer, resolve=True)
    # Lightning rejects a validation interval longer than the (single) training epoch.
    if isinstance(options.get("val_check_interval"), int):
        options["val_check_interval"] = min(options["val_check_interval"],
                                            int(cfg.train.max_steps))
    # Rows reach metrics.csv with each checkpoint, so a killed run's log matches its resume.
    loggers: list[Any] = [AppendingCSVLogger(out_dir, name="logs", version="",
                                             flush_logs_every_n_steps=int(cfg.train.ckpt_every))]
    try:  # TensorBoard when it is installed
        import tensorboard  # noqa: F401
        from lightning.pytorch.loggers import TensorBoardLogger

        loggers.append(TensorBoardLogger(out_dir, name="tensorboard", version=""))
    except ImportError:
        pass
    stop = StopOnSignal(out_dir / "checkpoints" / "last.ckpt")
    callbacks = [ckpt, stop, LearningRateMonitor(logging_interval="step")]  # lr-Adam/PART columns
    if options.get("enable_progress_bar", True):
        callbacks.append(StepProgressBar())
    trainer = L.Trainer(default_root_dir=out_dir, logger=loggers, callbacks=callbacks,
                        **options)
    return trainer, ckpt


def check_run_dir(out_dir: Path, resume: bool) -> None:
    """Refuse to start a run in a folder that holds one (finished or interrupted: it would
    be replaced); ``train.resume=true`` continues the folder's run from its checkpoint."""
    last = out_dir / "checkpoints" / "last.ckpt"
    if resume and not last.is_file():
        raise InputError(last, "train.resume=true, but there is no checkpoint to resume from: "
                         "this is not a training run folder, or its run was killed before "
                         "its first checkpoint (start it again without train.resume)")
    if resume:
        return
    if (out_dir / "train_summary.json").is_file():
        raise ConfigError(f"{out_dir} holds a finished training run: train into a new "
                          f"hydra.run.dir (to extend it: train.init.predictor={out_dir}/bundle, "
                          "or train.resume=true with a larger train.steps)")
    if last.is_file():
        raise ConfigError(f"{out_dir} holds an interrupted training run: add train.resume=true "
                          "to continue it, or train into a new hydra.run.dir")


def configure_process(train: DictConfig) -> None:
    """The training process's torch threads (``train.threads``) and malloc settings
    (``train.keep_freed_memory``, :func:`nfp.learn.allocator.keep_freed_memory`)."""
    if train.get("threads"):
        torch.set_num_threads(int(train.threads))
    if train.get("keep_freed_memory") and keep_freed_memory():
        log.info("malloc keeps freed memory for reuse (train.keep_freed_memory)")


@register("task", "train")
def train_task(cfg: DictConfig, out_dir: Path) -> dict[str, Any]:
    """Train ``cfg.stage``; write checkpoints/, logs/, val/ grids and bundle/."""
    stage = cfg.stage
    if stage == "joint" and not (cfg.train.init.denoiser or cfg.train.init.predictor):
        log.warning("stage=joint without train.init.denoiser/predictor: starting from random "
                    "weights (the paper fine-tunes the stage-1 networks)")
    if stage == "denoiser" and cfg.denoiser.name == "none":
        raise ConfigError("stage=denoiser needs a trainable denoiser (denoiser=nafnet)")
    clean_weight = float(cfg.train.get("clean_weight") or 0)
    if clean_weight > 0 and not cfg.data.get("clean_fraction"):
        raise ConfigError("train.clean_weight needs data.clean_fraction > 0: no sample is "
                          "drawn clean, so the loss would never act")
    configure_process(cfg.train)
    max_steps = int(cfg.train.max_steps)
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    model = build_model(cfg)
    loaded, grown = initialise(model, cfg.train.init)
    for line in loaded:
        log.info("initialised %s", line)
    module = NfpModule(
        model, stage, lr=float(cfg.train.lr or STAGE_LR[stage]), lr_min=float(cfg.train.lr_min),
        max_steps=max_steps, render_weight=float(cfg.train.render_weight),
        render_views=int(cfg.train.render_views),
        denoise_weight=float(cfg.train.denoise_weight),
        clean_weight=clean_weight,
        saturated_weight=float(cfg.train.get("saturated_weight", 1.0)),
        saturated_region=str(cfg.train.get("saturated_region", "near")),
        halo_weight=float(cfg.train.get("halo_weight", 1.0)),
        halo_margin=int(cfg.train.get("halo_margin", HALO_MARGIN)),
        normal_weight=float(cfg.train.get("normal_weight") or 0),
        map_weights=dict(cfg.train.get("map_weights") or {}),
        stage1_render_weight=float(cfg.train.get("stage1_render_weight") or 0),
        ema=float(cfg.train.get("ema") or 0), grid_dir=str(out_dir / "val"), seed=int(cfg.seed),
        budget_s=budget_seconds(cfg), part_lr=dict(cfg.train.get("part_lr") or {}),
        grown=grown,
    )
    data = NfpDataModule(cfg, max_steps)
    trainer, ckpt = make_trainer(cfg, out_dir)
    last = out_dir / "checkpoints" / "last.ckpt"
    start = time.time()
    with warnings.catch_warnings():
        # Lightning warns that a run resumed mid-epoch may see other data; ours continues
        # where it stopped: the sampler starts at the resumed step's sample and counts the
        # whole run's (OffsetSampler; test_interrupted_run_resumes_to_the_same_weights).
        warnings.filterwarnings("ignore", message=".*your dataloader is not resumable")
        # The resumed checkpoint is read weights_only, like every other file nfp loads.
        trainer.fit(module, datamodule=data, ckpt_path=last if cfg.train.resume else None,
                    weights_only=True)
    if trainer.global_step % max(1, int(cfg.train.val_every)) != 0:
        trainer.validate(module, datamodule=data, verbose=False)  # every run ends validated
    module.swap_ema()  # the bundle gets the averaged weights
    wall = time.time() - start
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
    sched = module.schedule()
    facts = {"stage": stage, "steps": int(trainer.global_step), "wall_time_s": round(wall, 1),
             "fit_time_s": round(module.fit_seconds(), 1),  # every fit, a resumed run's too
             "initialised_from": loaded, "val_metrics": metrics,
             "schedule": {"progress": round(sched.progress, 4), "bound": sched.bound,
                          "lr_end": {g["name"]: g["lr"] for g in sched.optimizer.param_groups}}}
    # Every rank records a fingerprint of its weights (distributed runs must agree);
    # only rank 0 writes the shared outputs.
    with atomic_write(out_dir / "ranks" / f"rank{trainer.global_rank}.json") as tmp:
        tmp.write_text(json.dumps({"rank": trainer.global_rank, "steps": trainer.global_step,
                                   "weights_fingerprint": fingerprint(model)}))
    if not trainer.is_global_zero:
        return facts
    if stage != "denoiser":
        facts["val_mean_baseline"] = mean_baseline(data.train_set, data.val_set)
    if stage == "predictor" and not cfg.train.init.denoiser:
        without_untrained_denoiser(model)
    save_bundle(model, out_dir / "bundle", extra={"training": facts})
    write_json(out_dir / "train_summary.json", facts)
    log.info("trained %s for %d steps in %.0f s; bundle: %s", stage, trainer.global_step, wall,
             out_dir / "bundle")
    print(f"nfp train: stage={stage} steps={trainer.global_step} "
          + " ".join(f"{k}={v:.4f}" for k, v in sorted(metrics.items()) if k.startswith("val/")))
    if "val_mean_baseline" in facts:
        print("  predict-the-mean baseline: " + " ".join(
            f"val/rmse_{k}={v:.4f}" for k, v in facts["val_mean_baseline"].items()))
    print(f"  bundle: {out_dir / 'bundle'}  checkpoints: {ckpt.dirpath}")
    return facts


def train_preflight(cfg: DictConfig, out_dir: Path) -> None:
    """Before anything is written to ``out_dir`` (nfp.app.runner.run calls it)."""
    check_run_dir(out_dir, bool(cfg.train.resume))


train_task.preflight = train_preflight  # type: ignore[attr-defined]
