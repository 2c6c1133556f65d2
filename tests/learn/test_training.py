"""Training: a smoke run per stage, joint initialisation, resume, DDP on 2 CPU processes."""

from __future__ import annotations

import csv
import hashlib
import json
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
import torch

from nfp.app import runner as app
from nfp.app.loading import compose_config
from nfp.errors import ConfigError, InputError
from nfp.learn.model import DEFAULT_MODEL, WEIGHTS_FILE, build_model, load_bundle
from nfp.learn.training import NfpModule, checkpoint_weights
from nfp.physics.svbrdf import MAP_NAMES, SVBRDF
from tests.benchmark_scripts import load_script

REPO = Path(__file__).resolve().parents[2]
# Samples of 32 px (not the default 256 px) for 16-px crops: the materials are generated
# per sample, and at 256 px that costs more than the tiny step.
TINY = ["model.width=4", "data.resolution=16", "data.sample_size=32", "data.batch_size=2",
        "data.val_size=2", "trainer.enable_progress_bar=false", "trainer.accelerator=cpu"]


def train(tmp: Path, stage: str, steps: int, *extra: str) -> dict:
    given = {e.split("=")[0] for e in extra}  # extra overrides replace TINY's
    cfg = compose_config(["task=train", f"stage={stage}", f"train.steps.{stage}={steps}",
                          f"train.val_every={steps}", f"train.ckpt_every={max(1, steps // 2)}",
                          *(t for t in TINY if t.split("=")[0] not in given), *extra])
    return app.run(cfg, tmp)


@pytest.mark.parametrize("stage", ["denoiser", "predictor", "joint"])
def test_two_step_smoke_run_per_stage(stage, tmp_path):
    facts = train(tmp_path, stage, 2)
    assert facts["steps"] == 2
    assert (tmp_path / "checkpoints" / "last.ckpt").is_file()
    assert (tmp_path / "logs" / "metrics.csv").is_file()
    assert list((tmp_path / "val").glob("val_step*.png"))
    model = load_bundle(tmp_path / "bundle")
    assert json.loads((tmp_path / "bundle" / "config.json").read_text())["training"]["stage"] \
        == stage
    svbrdf = model.predict(torch.rand(1, 3, 16, 16), torch.rand(1, 3, 16, 16) * 0.1)
    assert svbrdf.shape == (1, 16, 16)
    key = "val/denoise_rmse" if stage == "denoiser" else "val/rmse_R"
    assert key in facts["val_metrics"]


def sha256(path: Path) -> str:
    """The first 12 hex digits of a file's SHA-256, as ``initialised_from`` names it."""
    return hashlib.sha256(path.read_bytes()).hexdigest()[:12]


def test_joint_stage_starts_from_stage_one_weights(tmp_path):
    train(tmp_path / "den", "denoiser", 2)
    train(tmp_path / "pred", "predictor", 2)
    den = load_bundle(tmp_path / "den" / "bundle").denoiser.state_dict()
    pred = load_bundle(tmp_path / "pred" / "bundle").predictor.state_dict()
    facts = train(tmp_path / "joint", "joint", 1,
                  f"train.init.denoiser={tmp_path / 'den' / 'bundle'}",
                  f"train.init.predictor={tmp_path / 'pred' / 'checkpoints' / 'last.ckpt'}",
                  "train.lr=1e-12", "train.lr_min=1e-12")
    assert facts["initialised_from"] == [
        f"denoiser <- {tmp_path / 'den' / 'bundle'} "
        f"(sha256 {sha256(tmp_path / 'den' / 'bundle' / WEIGHTS_FILE)})",
        f"predictor <- {tmp_path / 'pred' / 'checkpoints' / 'last.ckpt'} "
        f"(sha256 {sha256(tmp_path / 'pred' / 'checkpoints' / 'last.ckpt')})"]
    joint = load_bundle(tmp_path / "joint" / "bundle")
    for a, b in zip(den.values(), joint.denoiser.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-6)
    for a, b in zip(pred.values(), joint.predictor.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-6)


def test_part_lr_gives_each_network_its_own_lr_and_floor(tmp_path):
    facts = train(tmp_path, "joint", 4, "train.lr=1e-3", "train.lr_min=1e-4",
                  "train.part_lr.denoiser=0.25", "train.part_lr.predictor=2",
                  "trainer.log_every_n_steps=1")
    assert facts["schedule"]["lr_end"] == {"denoiser": pytest.approx(2.5e-5),
                                           "predictor": pytest.approx(2e-4)}
    with (tmp_path / "logs" / "metrics.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r.get("lr-Adam/denoiser")]
    first = rows[0]
    assert float(first["lr-Adam/denoiser"]) == pytest.approx(2.5e-4)
    assert float(first["lr-Adam/predictor"]) == pytest.approx(2e-3)
    model = build_model(compose_config(["stage=joint", *TINY]))
    for key, value in (("denoiser", 0), ("noise", 1)):
        with pytest.raises(ConfigError, match="part_lr"):
            NfpModule(model, "joint", lr=1e-4, lr_min=1e-5, max_steps=1, part_lr={key: value})


def test_init_grow_extends_a_trained_predictor_with_blocks_of_their_own_lr(tmp_path):
    train(tmp_path / "pred", "predictor", 2)
    bundle = tmp_path / "pred" / "bundle"
    grown = "predictor.sizes={width:4,enc_blocks:[1,1,1,2],middle_blocks:2,dec_blocks:[1,1,1,1]}"
    with pytest.raises(InputError, match=r"missing keys: net\.encoders_albedo\.3\.1\."):
        train(tmp_path / "strict", "joint", 1, f"train.init.predictor={bundle}", grown)
    facts = train(tmp_path / "joint", "joint", 2, f"train.init.predictor={bundle}", grown,
                  "train.init.grow=true", "train.lr=1e-3", "train.lr_min=1e-3",
                  "train.part_lr.grown=10", "trainer.log_every_n_steps=1")
    assert facts["initialised_from"] == [
        f"predictor <- {bundle} (sha256 {sha256(bundle / WEIGHTS_FILE)}, +4 NAFBlocks)"]
    assert facts["schedule"]["lr_end"] == {"denoiser": pytest.approx(1e-3),
                                           "predictor": pytest.approx(1e-3),
                                           "grown": pytest.approx(1e-2)}
    model = load_bundle(tmp_path / "joint" / "bundle")  # the grown architecture, from its config
    assert len(model.predictor.net.middle_blks_albedo) == 2


def test_interrupted_run_resumes_to_the_same_weights(tmp_path):
    """Stop a 6-step run after 2 steps, resume it: same step count and the same weights as
    an uninterrupted run (same data order, optimiser and schedule state). Before the
    sampler counted the whole run, the resumed epoch ended 2 steps early and its last 2
    steps replayed samples. Lightning warns on any mid-epoch resume of a loader without
    ``state_dict`` that the data may differ; the weights show it does not, and
    ``task=train`` keeps that false alarm from the user (asserted here)."""
    full = train(tmp_path / "full", "predictor", 6, "train.ckpt_every=2")
    train(tmp_path / "cut", "predictor", 6, "train.ckpt_every=2", "trainer.max_steps=2")
    last = tmp_path / "cut" / "checkpoints" / "last.ckpt"
    ckpt = torch.load(last, weights_only=True)
    assert ckpt["global_step"] == 2 and ckpt["fit_seconds"] > 0
    ckpt["fit_seconds"] = 1000.0  # as if the first fit had taken 1000 s
    torch.save(ckpt, last)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        resumed = train(tmp_path / "cut", "predictor", 6, "train.ckpt_every=2",
                        "train.resume=true")
    assert not [w for w in caught if "not resumable" in str(w.message)]
    assert resumed["steps"] == full["steps"] == 6
    # fit_time_s counts every fit of the run; wall_time_s is this command's
    assert 1000.0 < resumed["fit_time_s"] <= 1000.0 + resumed["wall_time_s"]
    a = load_bundle(tmp_path / "full" / "bundle").state_dict()
    b = load_bundle(tmp_path / "cut" / "bundle").state_dict()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=1e-5, atol=1e-6, msg=key)


def test_a_checkpoint_whose_optimiser_groups_differ_is_refused_on_resume(tmp_path):
    train(tmp_path, "predictor", 4, "train.ckpt_every=2", "trainer.max_steps=2")
    last = tmp_path / "checkpoints" / "last.ckpt"
    ckpt = torch.load(last, weights_only=True)
    del ckpt["optimizer_states"][0]["param_groups"][0]["name"]  # saved before named groups
    torch.save(ckpt, last)
    with pytest.raises(ConfigError, match=r"optimiser holds the groups \['\?'\], this run "
                                          r"trains \['predictor'\]"):
        train(tmp_path, "predictor", 4, "train.ckpt_every=2", "train.resume=true")


def test_a_run_extended_after_its_budget_keeps_one_last_checkpoint(tmp_path):
    """The budget's stop writes last.ckpt before any periodic checkpoint; the extension's
    checkpoints replace it (they went to last-v1.ckpt, and a later resume went back)."""
    cut = train(tmp_path, "predictor", 1000, "train.max_minutes=0.02", "train.ckpt_every=1000")
    steps = cut["steps"] + 2
    train(tmp_path, "predictor", steps, "train.ckpt_every=1", "train.resume=true")
    ckpts = tmp_path / "checkpoints"
    assert [p.name for p in ckpts.glob("last*.ckpt")] == ["last.ckpt"]
    assert torch.load(ckpts / "last.ckpt", weights_only=True)["global_step"] == steps


def test_resume_without_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(InputError, match="no checkpoint to resume from"):
        train(tmp_path, "predictor", 2, "train.resume=true")


def test_training_into_a_run_folder_is_refused(tmp_path):
    train(tmp_path, "predictor", 2)
    files = [*(tmp_path / "bundle").iterdir(), tmp_path / "config_resolved.yaml"]
    before = {p: p.read_bytes() for p in files}
    with pytest.raises(ConfigError, match="holds a finished training run"):
        train(tmp_path, "predictor", 1)
    assert {p: p.read_bytes() for p in files} == before  # the run's config too
    (tmp_path / "train_summary.json").unlink()  # as an interrupted run leaves it
    with pytest.raises(ConfigError, match=r"add train\.resume=true"):
        train(tmp_path, "predictor", 1)


def test_every_run_ends_validated(tmp_path):
    train(tmp_path, "predictor", 3, "train.val_every=2")
    assert (tmp_path / "val" / "val_step0000003.png").is_file()


def test_sigterm_saves_a_resumable_checkpoint_and_fails(tmp_path):
    import signal
    import time

    run = [sys.executable, "-m", "nfp", "task=train", "stage=predictor",
           "train.steps.predictor=60", "train.val_every=3", "train.ckpt_every=5",
           "trainer.log_every_n_steps=1", *TINY,
           f"hydra.run.dir={tmp_path}"]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(run, env=env, cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    while not list((tmp_path / "checkpoints").glob("step*.ckpt")) and time.time() < deadline:
        time.sleep(0.1)  # the first periodic checkpoint: steps 1-4 are logged
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 128 + signal.SIGTERM, err[-2000:]
    assert "train.resume=true" in err
    assert "weights_only" not in err  # Lightning's note on saving is answered (a full state)
    step = torch.load(tmp_path / "checkpoints" / "last.ckpt", weights_only=True)["global_step"]
    assert 5 <= step < 60 and not (tmp_path / "train_summary.json").exists()
    def rows() -> list[tuple[str, str, str]]:  # (step, train/loss, val/loss)
        with (tmp_path / "logs" / "metrics.csv").open() as f:
            return [(r["step"], r["train/loss"], r["val/loss"]) for r in csv.DictReader(f)]

    before = rows()
    with_bar = [a.replace("enable_progress_bar=false", "enable_progress_bar=true") for a in run]
    res = subprocess.run([*with_bar, "train.resume=true"], env=env, cwd=REPO,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "not resumable" not in res.stderr  # its data continues where it stopped
    # the resumed run's bar counts the run's steps: a total and an ETA from its start
    assert re.search(rf"Epoch 0:[^\r\n]* {step + 1}/60 \[", res.stdout), res.stdout[-2000:]
    assert json.loads((tmp_path / "train_summary.json").read_text())["steps"] == 60
    after = rows()
    # The earlier rows survive, validation rows included, although the resumed run logs
    # training rows (fewer columns) before its first validation.
    assert any(r[2] for r in before) and any(r[1] for r in before)
    assert after[: len(before)] == before and len(after) > len(before)


def test_resumed_log_keeps_the_earlier_columns_and_rows(tmp_path):
    """A resumed run whose first rows have fewer columns (training rows before its first
    validation) appends them; Lightning's writer rewrote the file with the new rows' columns
    only and failed on the earlier validation rows, losing the log."""
    from nfp.app.tasks.train import AppendingCSVLogger

    log = tmp_path / "logs" / "metrics.csv"
    log.parent.mkdir()
    log.write_text("epoch,step,train/loss,val/loss\n0,9,0.5,\n0,9,,0.7\n")
    logger = AppendingCSVLogger(tmp_path, name="logs", version="")
    logger.log_metrics({"epoch": 0, "train/loss": 0.4}, step=10)
    logger.save()
    logger.log_metrics({"epoch": 0, "train/loss": 0.3, "train/extra": 1.0}, step=11)
    logger.save()  # a new column: the file is rewritten with every earlier row
    with log.open() as f:
        rows = [(r["step"], r["train/loss"], r["val/loss"], r["train/extra"])
                for r in csv.DictReader(f)]
    assert rows == [("9", "0.5", "", ""), ("9", "", "0.7", ""), ("10", "0.4", "", ""),
                    ("11", "0.3", "", "1.0")]


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def budget_cosine(max_steps: int, budget_s: float | None, clock: FakeClock | None = None):
    from nfp.learn.training import BudgetCosine

    opt = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=1.0)
    return opt, BudgetCosine(opt, max_steps, [0.1], budget_s, clock or FakeClock())


def test_budget_cosine_without_a_budget_is_the_step_cosine():
    opt, sched = budget_cosine(10, None)
    ref_opt = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=1.0)
    ref = torch.optim.lr_scheduler.CosineAnnealingLR(ref_opt, T_max=10, eta_min=0.1)
    for _ in range(10):
        opt.step(), sched.step(), ref_opt.step(), ref.step()
        assert sched.get_last_lr()[0] == pytest.approx(ref.get_last_lr()[0], rel=1e-9)
    assert sched.get_last_lr()[0] == pytest.approx(0.1) and sched.bound == "steps"


def test_budget_cosine_ends_with_the_time_budget_and_never_rises():
    clock = FakeClock()
    opt, sched = budget_cosine(1000, 10.0, clock)
    lrs = []
    for _ in range(10):  # 1 s per step: the budget, not the 1000 steps, ends the schedule
        clock.t += 1.0
        opt.step(), sched.step()
        lrs.append(sched.get_last_lr()[0])
    assert lrs[4] == pytest.approx(0.1 + 0.9 * 0.5)  # half the budget: half-way down
    assert lrs[-1] == pytest.approx(0.1) and sched.progress == 1.0 and sched.bound == "time"
    clock.t -= 5.0  # a clock that seems to go back does not raise the lr
    opt.step(), sched.step()
    assert sched.get_last_lr()[0] == pytest.approx(0.1)


def test_budget_cosine_resumes_the_rest_of_its_schedule_in_a_new_budget(tmp_path):
    clock = FakeClock()
    opt, sched = budget_cosine(1000, 10.0, clock)
    for _ in range(5):
        clock.t += 1.0
        opt.step(), sched.step()
    torch.save({"sched": sched.state_dict()}, tmp_path / "s.pt")
    state = torch.load(tmp_path / "s.pt", weights_only=True)["sched"]  # as checkpoints load
    clock = FakeClock()
    opt, resumed = budget_cosine(1000, 4.0, clock)  # resumed with a 4-s budget
    resumed.load_state_dict(state)
    resumed.start_clock()
    assert resumed.progress == pytest.approx(0.5)
    clock.t += 2.0  # half the new budget: half of the remaining half
    opt.step(), resumed.step()
    assert resumed.progress == pytest.approx(0.75)
    opt, longer = budget_cosine(15, None)  # resumed at step 5 with 15 steps in all
    longer.load_state_dict(state)
    longer.start_clock()
    for _ in range(5):  # half of the 10 steps left
        opt.step(), longer.step()
    assert longer.progress == pytest.approx(0.75)
    ref_opt = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=1.0)
    old = torch.optim.lr_scheduler.CosineAnnealingLR(ref_opt, T_max=10)  # earlier checkpoints
    for _ in range(5):
        ref_opt.step(), old.step()
    opt, converted = budget_cosine(10, None)
    converted.load_state_dict(old.state_dict())
    converted.start_clock()
    opt.step(), converted.step()
    assert converted.progress == pytest.approx(0.6)


def test_the_budget_stops_a_run_when_its_schedule_is_spent(tmp_path):
    """StopOnSignal stops on the schedule's clock, not one of its own: a step before the
    schedule's time is up it goes on, after it it saves and stops, at lr_min."""
    import types

    from nfp.app.tasks.train import StopOnSignal

    clock = FakeClock()
    opt, sched = budget_cosine(1000, 10.0, clock)
    saved: list[Path] = []
    trainer = types.SimpleNamespace(
        strategy=types.SimpleNamespace(reduce_boolean_decision=lambda d, all=True: d),
        save_checkpoint=lambda path, weights_only: saved.append(path), loggers=[],
        global_step=1, should_stop=False,
        lr_scheduler_configs=[types.SimpleNamespace(scheduler=sched)])
    stop = StopOnSignal(tmp_path / "last.ckpt")
    for t, stops in ((9.99, False), (10.0, True)):
        clock.t = 100.0 + t
        opt.step(), sched.step()
        stop.on_train_batch_end(trainer)
        assert trainer.should_stop is stops and len(saved) == int(stops)
    assert sched.seconds_left() == 0.0 and opt.param_groups[0]["lr"] == pytest.approx(0.1)


def test_a_time_budgeted_run_ends_at_the_bottom_of_its_schedule(tmp_path, capsys):
    facts = train(tmp_path, "predictor", 100000, "train.max_minutes=0.08", "train.lr=1e-3",
                  "train.lr_min=1e-5", "trainer.log_every_n_steps=1",
                  "trainer.enable_progress_bar=true")
    # the bar shows the budget's time left (4.8 s), not only the 100000 steps' ETA
    assert re.search(r"budget left=0:00:0[0-5]", capsys.readouterr().out)
    assert 0 < facts["steps"] < 100000
    assert facts["schedule"]["bound"] == "time" and facts["schedule"]["progress"] == 1.0
    assert facts["schedule"]["lr_end"] == {"predictor": pytest.approx(1e-5)}
    with (tmp_path / "logs" / "metrics.csv").open() as f:
        lrs = [float(r[key]) for r in csv.DictReader(f) if r.get(key := "lr-Adam/predictor")]
    assert len(lrs) >= 2 and lrs[0] <= 1e-3 and lrs == sorted(lrs, reverse=True)  # falling


def test_another_ranks_signal_or_budget_stops_this_rank_too(tmp_path):
    """StopOnSignal takes its decisions across ranks (a rank that saved alone would wait
    for the others at the checkpoint forever)."""
    import types

    from nfp.app.tasks.train import StopOnSignal, TrainingInterrupted

    others: list[bool] = []  # what the other ranks decide, call by call

    def reduce_boolean_decision(decision: bool, all: bool = True) -> bool:
        return decision or others.pop(0)

    saved: list[tuple[Path, bool]] = []  # (path, weights_only): a full state to resume from
    trainer = types.SimpleNamespace(
        strategy=types.SimpleNamespace(reduce_boolean_decision=reduce_boolean_decision),
        save_checkpoint=lambda path, weights_only: saved.append((path, weights_only)),
        loggers=[], global_step=5, should_stop=False, lr_scheduler_configs=[])
    stop = StopOnSignal(tmp_path / "last.ckpt")  # no budget, no signal on this rank
    others[:] = [False, False]
    stop.on_train_batch_end(trainer)
    assert not trainer.should_stop and not saved
    others[:] = [False, True]  # another rank is past the budget
    stop.on_train_batch_end(trainer)
    assert trainer.should_stop and saved == [(tmp_path / "last.ckpt", False)]
    others[:] = [True]  # another rank got SIGTERM
    with pytest.raises(TrainingInterrupted, match="SIGTERM"):
        stop.on_train_batch_end(trainer)


def test_ddp_two_cpu_processes_train_the_same_weights(tmp_path):
    """Under a time budget too: the ranks stop at the same step and follow one lr
    schedule (each rank's own clock would give each its own)."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    res = subprocess.run(
        [sys.executable, "-m", "nfp", "task=train", "stage=predictor", "trainer=ddp",
         "trainer.devices=2", "trainer.accelerator=cpu",  # CPU DDP uses gloo
         "train.steps.predictor=100000", "train.max_minutes=0.05", "train.val_every=100000",
         "train.ckpt_every=100000", *TINY, f"hydra.run.dir={tmp_path}"],
        capture_output=True, text=True, env=env, timeout=600, cwd=REPO)
    assert res.returncode == 0, res.stderr[-3000:]
    ranks = [json.loads((tmp_path / "ranks" / f"rank{r}.json").read_text()) for r in (0, 1)]
    assert 0 < ranks[0]["steps"] == ranks[1]["steps"] < 100000
    assert ranks[0]["weights_fingerprint"] == pytest.approx(ranks[1]["weights_fingerprint"],
                                                            rel=1e-9)
    assert (tmp_path / "bundle" / "weights.safetensors").is_file()


def forward_at(model, stage: str, batch: dict, key: str, values: tuple, **fixed) -> tuple:
    """``(losses, extras)`` of ``NfpModule._forward`` on ``batch``, keyed by each value of
    the hyperparameter ``key`` (a fresh module per value, the other settings ``fixed``)."""
    from nfp.learn.training import NfpModule

    losses, extras = {}, {}
    for v in values:
        module = NfpModule(model, stage, lr=1e-4, lr_min=1e-5, max_steps=1, **fixed, **{key: v})
        with torch.no_grad():
            losses[v], extras[v] = module._forward(batch)
    return losses, extras


def test_training_runs_channels_last_with_the_same_loss_and_gradients():
    """NfpModule puts the networks in channels-last memory format (the faster layout on a
    CPU), in place; the joint loss and every gradient are those of the NCHW model."""
    import copy

    from torch.utils.data import default_collate

    from nfp.learn.data import dataset

    def first_3x3(model: torch.nn.Module) -> torch.Tensor:
        # a full (not depthwise) 3x3: a (C, 1, 3, 3) weight reads as both layouts
        return next(m.weight for m in model.modules() if isinstance(m, torch.nn.Conv2d)
                    and m.kernel_size == (3, 3) and m.groups == 1 and m.in_channels > 1)

    def loss_and_grads(model: torch.nn.Module) -> tuple[torch.Tensor, list[torch.Tensor]]:
        out = model(batch["noisy_near"], batch["noisy_far"])
        loss = (out.svbrdf - batch["maps"]).abs().mean()
        loss.backward()
        return loss.detach(), [p.grad for p in model.parameters()]

    cfg = compose_config(["stage=joint", *TINY])
    batch = default_collate([dataset(cfg, "val", 16)[i] for i in range(2)])
    nchw = build_model(cfg)
    converted = copy.deepcopy(nchw)
    module = NfpModule(converted, "joint", lr=1e-4, lr_min=1e-5, max_steps=1, render_weight=0)
    assert module.model is converted
    assert first_3x3(converted).is_contiguous(memory_format=torch.channels_last)
    assert not first_3x3(nchw).is_contiguous(memory_format=torch.channels_last)
    want_loss, want_grads = loss_and_grads(nchw)
    got_loss, got_grads = loss_and_grads(converted)
    torch.testing.assert_close(got_loss, want_loss)
    for got, want in zip(got_grads, want_grads, strict=True):
        torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-6)


def test_joint_denoise_weight_adds_the_denoisers_l1():
    """The joint loss gains denoise_weight x the L1 of the denoised to the clean captures."""
    from torch.utils.data import default_collate

    from nfp.learn.data import dataset

    cfg = compose_config(["stage=joint", *TINY])
    batch = default_collate([dataset(cfg, "val", 16)[i] for i in range(2)])
    losses, extras = forward_at(build_model(cfg), "joint", batch, "denoise_weight", (0.0, 2.5),
                                render_weight=0)
    l1 = sum((extras[2.5][k] - batch[k]).abs().mean() for k in ("near", "far"))
    want = 2.5 * l1
    assert float(want) > 0 and "denoise_loss" in extras[2.5] and "denoise_loss" not in extras[0.0]
    torch.testing.assert_close(losses[2.5] - losses[0.0], want)


def test_clean_weight_asks_the_denoiser_to_leave_the_clean_samples_alone(tmp_path):
    """clean_weight adds the L1 of the denoised captures to their inputs over each input's
    mean, averaged over the samples drawn clean (data.clean_fraction) and nothing for the
    hand-held ones."""
    from torch.utils.data import default_collate

    from nfp.learn.data import dataset
    from nfp.learn.training import NfpModule

    cfg = compose_config(["stage=joint", "data.clean_fraction=0.5", *TINY])
    ds = dataset(cfg, "train", 16)
    items = [ds[i] for i in range(12)]
    flags = [float(it["clean"]) for it in items]
    assert 0 < sum(flags) < len(flags)  # both kinds drawn
    for it in items:  # a clean sample's inputs are its clean captures
        assert torch.equal(it["noisy_far"], it["far"]) == bool(it["clean"])
    batch = default_collate(items)
    model = build_model(cfg)
    losses, extras = forward_at(model, "joint", batch, "clean_weight", (0.0, 1.5),
                                render_weight=0)
    out = extras[1.5]
    per = sum((out[k] - batch[k]).abs().flatten(1).mean(1) / batch[k].flatten(1).mean(1)
              for k in ("near", "far"))
    clean = batch["clean"].bool()
    want = 1.5 * per[clean].mean()
    assert float(per[clean].mean()) > 0 and "clean_loss" not in extras[0.0]
    torch.testing.assert_close(losses[1.5] - losses[0.0], want)
    with pytest.raises(ConfigError, match="clean_weight must be >= 0"):
        NfpModule(model, "joint", lr=1e-4, lr_min=1e-5, max_steps=1, clean_weight=-1.0)
    with pytest.raises(ConfigError, match=r"clean_weight needs data\.clean_fraction > 0"):
        train(tmp_path, "joint", 1, "train.clean_weight=1", "data.clean_fraction=0")


def constant_batch(d: float, r: float, s: float) -> tuple:
    """A tiny predictor-stage model and the 8-bit ideal captures of a 32-px constant
    material at the default capture: ``(model, batch)``."""
    from nfp.learn.data import quantize
    from nfp.physics.render import capture_pair

    model = build_model(compose_config(["stage=predictor", *TINY]))
    m = SVBRDF.constant(d=d, r=r, s=s, size=32)
    near, far = (quantize(t, 2.2, 8) for t in capture_pair(m, 2.414, 10.0, 16.0))
    return model, {"near": near, "far": far, "maps": m.to_network()}


def test_saturated_weight_scales_the_l1_under_the_clipped_highlight():
    """saturated_weight w adds (w - 1) x the L1 over the clipped near highlight of a glossy
    constant material and its margin, and nothing where no pixel is clipped."""
    from nfp.learn.training import SATURATED_MARGIN, clipped_region

    model, batch = constant_batch(0.3, 0.15, 0.5)
    near = batch["near"]
    losses, extras = forward_at(model, "predictor", batch, "saturated_weight", (1.0, 4.0))
    mask = clipped_region(near, model.relation.clip_level)
    disc = near.amax(1, keepdim=True) >= model.relation.clip_level
    assert 0 < float(disc.float().mean()) < float(mask.mean()) < 0.5  # a disc and its margin
    edge = int(disc[0, 0, 16].nonzero().max())  # the disc's last pixel on row 16
    assert [float(mask[0, 0, 16, edge + SATURATED_MARGIN + i]) for i in (0, 1)] == [1.0, 0.0]
    err = (extras[4.0]["svbrdf"] - batch["maps"]).abs()
    torch.testing.assert_close(losses[4.0] - losses[1.0], 3 * (err * mask).mean())
    dark = {k: v * 0.2 for k, v in batch.items() if k != "maps"} | {"maps": batch["maps"]}
    dark_losses, _ = forward_at(model, "predictor", dark, "saturated_weight", (1.0, 4.0))
    torch.testing.assert_close(dark_losses[4.0], dark_losses[1.0])  # nothing clips


def test_saturated_region_far_unclipped_leaves_out_what_both_photos_lose():
    """saturated_region=far_unclipped weights only the near highlight's pixels whose far
    capture is not clipped: a metal's far disc takes the middle out of the region."""
    from nfp.learn.training import NfpModule, clipped_region

    model, batch = constant_batch(0.05, 0.25, 0.6)
    near, far, level = batch["near"], batch["far"], model.relation.clip_level
    whole = clipped_region(near, level)
    region = clipped_region(near, level, far=far)
    both = (far.amax(1, keepdim=True) >= level) & (whole > 0)
    assert float(both.float().mean()) > 0 and 0 < float(region.sum()) < float(whole.sum())
    assert not bool(region[both].any())  # where both clip, nothing is weighted
    losses, extras = forward_at(model, "predictor", batch, "saturated_weight", (1.0, 4.0),
                                saturated_region="far_unclipped")
    err = (extras[4.0]["svbrdf"] - batch["maps"]).abs()
    torch.testing.assert_close(losses[4.0] - losses[1.0], 3 * (err * region).mean())
    with pytest.raises(ConfigError, match="saturated_region"):
        NfpModule(model, "predictor", lr=1e-4, lr_min=1e-5, max_steps=1,
                  saturated_region="far")


def test_halo_weight_scales_the_l1_on_the_ring_around_the_highlight():
    """halo_weight w adds (w - 1) x the L1 over the ring within halo_margin px of the clipped
    near highlight, outside the highlight and its own margin; a margin inside that one is
    refused."""
    from nfp.app.config import TrainConfig
    from nfp.learn.training import (
        HALO_MARGIN,
        SATURATED_MARGIN,
        NfpModule,
        clipped_region,
        halo_region,
    )

    assert TrainConfig.halo_margin == HALO_MARGIN  # the schema spells the default out
    model, batch = constant_batch(0.3, 0.15, 0.5)
    near, level = batch["near"], model.relation.clip_level
    ring = halo_region(near, level, 12)
    inner = clipped_region(near, level)
    assert float(ring.sum()) > 0 and not bool(ring[inner > 0].any())
    edge = int((near.amax(1)[0, 16] >= level).nonzero().max())  # the disc's last pixel, row 16
    assert [float(ring[0, 0, 16, edge + k]) for k in (SATURATED_MARGIN, SATURATED_MARGIN + 1,
                                                      12, 13)] == [0.0, 1.0, 1.0, 0.0]
    losses, extras = forward_at(model, "predictor", batch, "halo_weight", (1.0, 3.0),
                                halo_margin=12)
    err = (extras[3.0]["svbrdf"] - batch["maps"]).abs()
    torch.testing.assert_close(losses[3.0] - losses[1.0], 2 * (err * ring).mean())
    with pytest.raises(ConfigError, match="halo_margin"):
        NfpModule(model, "predictor", lr=1e-4, lr_min=1e-5, max_steps=1,
                  halo_margin=SATURATED_MARGIN)


def test_map_weights_scale_each_maps_l1():
    """A specular weight of 3 adds 2x the specular channels' share of the L1; unit
    weights are the plain L1; unknown maps and negative weights are refused."""
    from torch.nn import functional as F
    from torch.utils.data import default_collate

    from nfp.learn.data import dataset
    from nfp.learn.training import MAP_SLICES, NfpModule, channel_weights

    cfg = compose_config(["stage=predictor", *TINY])
    assert dict(cfg.train.map_weights) == dict.fromkeys(MAP_NAMES, 1.0)  # each map, weight 1
    batch = default_collate([dataset(cfg, "val", 16)[i] for i in range(2)])
    model = build_model(cfg)
    losses = {}
    for weights in ({}, {"specular": 3.0}):
        module = NfpModule(model, "predictor", lr=1e-4, lr_min=1e-5, max_steps=1,
                           map_weights=weights)
        with torch.no_grad():
            losses[bool(weights)], extras = module._forward(batch)
    err = (extras["svbrdf"] - batch["maps"]).abs()
    torch.testing.assert_close(losses[False], F.l1_loss(extras["svbrdf"], batch["maps"]))
    spec_share = err[:, MAP_SLICES["S"]].sum() / err.numel()
    assert float(spec_share) > 0
    torch.testing.assert_close(losses[True] - losses[False], 2 * spec_share)
    with pytest.raises(ConfigError, match=r"train\.map_weights key"):
        channel_weights({"albedo": 2.0})
    with pytest.raises(ConfigError, match="specular must be >= 0"):
        channel_weights({"specular": -1.0})


def test_normal_angle_loss_is_one_minus_the_cosine():
    from nfp.learn.training import normal_angle_loss

    maps = torch.zeros(1, 10, 4, 4)
    maps[:, 2] = 1  # flat
    tilted = maps.clone()
    theta = torch.tensor(0.3)
    tilted[:, 0], tilted[:, 2] = torch.sin(theta), torch.cos(theta)
    assert float(normal_angle_loss(maps, maps)) == pytest.approx(0, abs=1e-6)
    assert float(normal_angle_loss(tilted, maps)) == pytest.approx(1 - float(torch.cos(theta)))


def validate_script():
    return load_script("validate_checkpoints")


def test_validation_can_be_a_folder_part_the_run_does_not_fit(tmp_path):
    from nfp.learn.data import dataset

    for i in range(10):
        (tmp_path / f"m{i:02d}.png").touch()  # names only: no file is decoded here
    script = validate_script()
    folder = f"{{kind: folder, root: {tmp_path}, test_every: 4, weight: 1.0"
    cfg = script.validation_config(8, "handheld", [
        "data=deschaintre_split", f"data.root={tmp_path}",
        f"data.val_sources=[{folder}, part: val}}]"])
    assert cfg.eval.inputs == "handheld" and cfg.data.val_size == 8
    ds = dataset(cfg, "val", 32)
    assert [ds.sources[0][0].describe(i) for i in range(2)] == ["m04.png", "m09.png"]
    assert script.validation_config(3, "ideal").data.val_sources[0].kind == "material"


def test_validation_scores_of_several_runs_merge_and_bad_files_are_named(tmp_path,
                                                                         monkeypatch):
    script = validate_script()
    row = dict.fromkeys(script.KEYS, 0.1)
    (tmp_path / "a.json").write_text(json.dumps({"ideal": {"base": row}}))
    (tmp_path / "b.json").write_text(json.dumps({"ideal": {"good": row}, "handheld": {}}))
    merged, constant = script.merged_scores([tmp_path / "a.json", tmp_path / "b.json"])
    assert list(merged["ideal"]) == ["base", "good"] and merged["handheld"] == {}
    assert constant == {}
    (tmp_path / "bad.json").write_text(json.dumps({"ideal": {"x": {"N": 1}}}))
    with pytest.raises(InputError, match=r"bad\.json: is not a validate_checkpoints"):
        script.merged_scores([tmp_path / "bad.json"])
    monkeypatch.setattr("sys.argv", ["validate_checkpoints", "--judge",
                                     str(tmp_path / "a.json"), "--baseline", "nope"])
    with pytest.raises(InputError, match=r"a\.json: no scores of the baseline 'nope'"):
        script.main()


def test_constancy_is_measured_kept_and_judged_beside_the_scores(tmp_path, monkeypatch,
                                                                 capsys):
    """--constancy: the worst of every constant material's inside/outside deviations, and
    where, with every deviation; kept in --json beside the scores (not as an input kind)
    and printed by --judge."""
    from nfp.evaluation.clean_inputs import CONSTANTS, Constancy

    script = validate_script()

    def fake(model, d, r, s, symmetries, fill):
        assert symmetries == 2 and fill == "uniform"  # the entry points' defaults
        inside = dict.fromkeys(MAP_NAMES, 0.001)
        if (d, r, s) == CONSTANTS[-1]:
            inside["specular"] = 0.03  # the one cell over the criterion
        return Constancy((d, r, s), 1, inside, dict.fromkeys(MAP_NAMES, 0.002), None, None, None)

    def cells(materials):
        return {f"d={a} r={b} s={c}: {m} {w}":
                0.03 if ((a, b, c), m, w) == (CONSTANTS[-1], "specular", "inside")
                else 0.001 if w == "inside" else 0.002
                for a, b, c in materials for w in ("inside", "outside") for m in MAP_NAMES}

    monkeypatch.setattr(script, "constancy", fake)
    got = script.constancy_of(None, 2)
    d, r, s = CONSTANTS[-1]
    assert got == {"worst": 0.03, "where": f"d={d} r={r} s={s}: specular inside",
                   "cells": cells(CONSTANTS)}
    row = dict.fromkeys(script.KEYS, 0.1)
    ok = {"worst": 0.01, "where": "x"}
    (tmp_path / "a.json").write_text(json.dumps({"ideal": {"base": row, "c": row},
                                                 script.CONSTANCY: {"c": got, "base": ok}}))
    merged, constant = script.merged_scores([tmp_path / "a.json"])
    assert list(merged) == ["ideal"] and constant == {"c": got, "base": ok}
    monkeypatch.setattr("sys.argv", ["validate_checkpoints", "--judge",
                                     str(tmp_path / "a.json")])
    script.main()
    out = capsys.readouterr().out
    n = len(CONSTANTS)
    assert (f"fail  {n - 1} of {n} materials pass, worst 0.0300 (d={d} r={r} s={s}: specular "
            "inside)  c") in out
    assert "PASS  worst 0.0100 (x)  base" in out  # no cells: no count

    # A material whose near capture does not clip has no disc: left out and named.
    def unclipped(model, d, r, s, symmetries, fill):
        if (d, r, s) == CONSTANTS[0]:
            raise ValueError("does not saturate")
        return fake(model, d, r, s, symmetries, fill)

    monkeypatch.setattr(script, "constancy", unclipped)
    d0, r0, s0 = CONSTANTS[0]
    assert script.constancy_of(None, 2) == {**got, "cells": cells(CONSTANTS[1:]),
                                            "unclipped": [f"d={d0} r={r0} s={s0}"]}

    def never(model, d, r, s, symmetries, fill):
        raise ValueError("does not saturate")

    monkeypatch.setattr(script, "constancy", never)
    none = script.constancy_of(None, 2)
    assert none["worst"] is None
    assert "n/a   worst - (no constant material clips; not clipped, left out: " in (
        script.constancy_report({"m": none}))
    (tmp_path / "bad.json").write_text(json.dumps({"ideal": {}, script.CONSTANCY: {"c": 1}}))
    with pytest.raises(InputError, match=r"bad\.json: .*'constancy' is not candidate"):
        script.merged_scores([tmp_path / "bad.json"])


def test_the_relative_table_takes_a_baseline_without_a_denoiser():
    """A model with denoiser=none changes no ideal capture (denoise RMSE 0): its ratios
    print as n/a instead of dividing by zero."""
    script = validate_script()
    assert script.ratio(0.0, 0.0) == "n/a" and script.ratio(0.05, 0.0) == "n/a"
    assert script.ratio(0.03, 0.04) == "0.750"


def test_ema_weights_are_validated_and_exported(tmp_path):
    """With train.ema the bundle holds the average: between the initial and the final live
    weights, not equal to the live ones. The validation script scores and exports a
    checkpoint in its own run's model (here one with M_R of the raw captures)."""
    facts = train(tmp_path / "ema", "predictor", 4, "train.ema=0.5", "relation.mask_from=raw")
    live = torch.load(tmp_path / "ema" / "checkpoints" / "last.ckpt", weights_only=True)
    assert facts["steps"] == 4 and "ema" in live
    exported = load_bundle(tmp_path / "ema" / "bundle").predictor.state_dict()
    key = next(k for k in exported if k.endswith("weight"))
    state = {k.removeprefix("model.predictor."): v for k, v in live["state_dict"].items()}
    assert not torch.equal(exported[key], state[key])
    # A checkpoint scored on its own (benchmarks/validate_checkpoints.py): its EMA weights
    # (the bundle's, one average update later), in its run's model.
    run, script = tmp_path / "ema", validate_script()
    model = script.candidate(str(run / "checkpoints" / "last.ckpt"))
    assert model.relation.mask_from == "raw"
    for p, avg in zip(model.predictor.parameters(), live["ema"], strict=True):
        assert torch.equal(p, avg)  # the checkpoint's average, not its live weights
    torch.testing.assert_close(model.predictor.state_dict(), exported, atol=1e-3, rtol=0)
    model = script.candidate(str(run / "checkpoints" / "last.ckpt") + script.LIVE)
    torch.testing.assert_close(model.predictor.state_dict()[key], state[key], atol=0, rtol=0)
    script.export(str(run / "checkpoints" / "last.ckpt"), tmp_path / "out", None, "test")
    again = load_bundle(tmp_path / "out")
    assert again.relation.mask_from == "raw"
    torch.testing.assert_close(again.predictor.state_dict(), exported, atol=1e-3, rtol=0)
    (tmp_path / "elsewhere.ckpt").write_bytes((run / "checkpoints" / "last.ckpt").read_bytes())
    with pytest.raises(InputError, match=r"elsewhere\.ckpt.*no config_resolved\.yaml"):
        script.candidate(str(tmp_path / "elsewhere.ckpt"))
    with pytest.raises(InputError, match=r"weights\.safetensors.*is not a training checkpoint"):
        checkpoint_weights(tmp_path / "ema" / "bundle" / "weights.safetensors", model)
    # A run still training (no train_summary.json yet) is named, not a traceback.
    (run / "train_summary.json").rename(run / "summary.bak")
    with pytest.raises(InputError, match=r"train_summary\.json.*the run has not ended"):
        script.export(str(run / "checkpoints" / "last.ckpt"), tmp_path / "out2", None, None)
    assert not (tmp_path / "out2").exists()


def test_clean_fraction_and_curriculum(tmp_path):
    from nfp.learn.data import dataset

    cfg = compose_config(["data.clean_fraction=1.0", "data.curriculum=[[0.5,32]]", *TINY])
    ds = dataset(cfg, "train", 16, length=8)  # 4 steps of 2: the last two at 32 px
    sizes = [ds[i]["near"].shape[-1] for i in range(8)]
    assert sizes == [16, 16, 16, 16, 32, 32, 32, 32]
    assert all(torch.equal(ds[i]["noisy_far"], ds[i]["far"]) for i in range(8))
    noisy = dataset(compose_config(TINY), "train", 16, length=2)
    assert not torch.equal(noisy[0]["noisy_far"], noisy[0]["far"])


def test_gpu_recipe_runs_at_toy_scale_on_cpu(tmp_path, monkeypatch, shared_dir):
    """+experiment=gpu_default as the device machine runs it, shrunk to two CPU steps:
    it starts from the shipped default and leaves a loadable bundle."""
    monkeypatch.setenv("NFP_CACHE", str(tmp_path / "cache"))
    cfg = compose_config([
        "task=train", "+experiment=gpu_default", "device=cpu", "trainer.accelerator=cpu",
        "trainer.precision=32-true", "data.batch_size=2", "data.resolution=32",
        "data.sample_size=32", "data.bank=4", "data.bank_workers=0", "data.num_workers=0",
        "data.val_size=2", "train.steps.joint=2", "trainer.enable_progress_bar=false",
        f"data.root={shared_dir / 'data' / 'deschaintre2018'}"])
    facts = app.run(cfg, tmp_path / "run")
    assert facts["steps"] == 2
    # the default has no denoiser; the digest says which default it was
    assert facts["initialised_from"] == [
        f"predictor <- default (sha256 {sha256(DEFAULT_MODEL / WEIGHTS_FILE)})"]
    assert load_bundle(tmp_path / "run" / "bundle").capture["near"] == pytest.approx(2.414)
