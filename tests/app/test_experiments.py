"""Experiments end to end at a tiny scale: resumable variants, a joblib sweep, aggregation."""

from __future__ import annotations

import csv

import pytest

from tests.app.cli import nfp

TINY = ["train.steps.predictor=2", "train.steps.denoiser=2", "train.steps.joint=1",
        "train.val_every=2", "train.ckpt_every=2", "model.width=4", "data.resolution=16",
        "data.batch_size=2", "data.val_size=2", "data.test_size=2", "eval.resolution=16",
        "metrics.render_rmse.n_views=2", "trainer.enable_progress_bar=false"]


def test_experiment_writes_results_and_resumes(tmp_path):
    out = tmp_path / "exp"
    res = nfp("+experiment=ablation_te", *TINY, f"hydra.run.dir={out}")
    assert res.returncode == 0, res.stderr[-3000:]
    with (out / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["variant"] for r in rows] == ["wo_re", "wo_tbnet", "full"]
    assert all(float(r["R"]) > 0 for r in rows)
    assert (out / "results.md").is_file() and (out / "results.png").is_file()
    # Interrupted after two variants: the third is redone, the others are kept.
    kept = (out / "variants" / "wo_re" / "done.json").stat().st_mtime_ns
    (out / "variants" / "full" / "done.json").unlink()
    again = nfp("+experiment=ablation_te", *TINY, f"hydra.run.dir={out}")
    assert again.returncode == 0, again.stderr[-3000:]
    assert "variant wo_re already finished" in again.stdout + again.stderr
    assert (out / "variants" / "wo_re" / "done.json").stat().st_mtime_ns == kept
    assert (out / "variants" / "full" / "done.json").is_file()


def test_baseline_variants_train_nothing(tmp_path):
    """An experiment of one's own, from a plugin folder's conf/experiment/."""
    conf = tmp_path / "mine" / "conf" / "experiment"
    conf.mkdir(parents=True)
    (conf / "tiny_baselines.yaml").write_text(
        "# @package _global_\n"
        "defaults:\n  - override /task: experiment\n"
        "study:\n  name: tiny_baselines\n  stages: [predictor]\n  variants:\n"
        "    mean: [baseline=mean, baseline.samples=2]\n"
        "    optim_20: [baseline=optim, baseline.inputs=near_n, baseline.n=3,"
        " baseline.iterations=3]\n")
    out = tmp_path / "exp"
    res = nfp("+experiment=tiny_baselines", f"plugin_dirs=[{tmp_path / 'mine'}]", *TINY,
              f"hydra.run.dir={out}")
    assert res.returncode == 0, res.stderr[-3000:]
    assert not (out / "variants" / "mean" / "predictor").exists()
    assert "| optim_20 | 2 |" in (out / "results.md").read_text()


def test_joblib_sweep_then_aggregate(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_joblib_launcher")
    sweep = tmp_path / "sweep"
    res = nfp("-m", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "+experiment=distance",
              "capture.far=6,10", *TINY, f"hydra.sweep.dir={sweep}")
    assert res.returncode == 0, res.stderr[-3000:]
    assert (sweep / "0" / "results.csv").is_file() and (sweep / "1" / "results.csv").is_file()
    agg = tmp_path / "agg"
    res = nfp("task=aggregate", f"input.sweep={sweep}", f"hydra.run.dir={agg}")
    assert res.returncode == 0, res.stderr[-3000:]
    with (agg / "aggregate.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [float(r["capture.far"]) for r in rows] == [6.0, 10.0]
    assert float(rows[1]["R_rel"]) == pytest.approx(1.0)  # relative to h_F = 10
    assert (agg / "relative_rmse.png").is_file()
