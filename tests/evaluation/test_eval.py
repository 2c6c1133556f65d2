"""Metrics on known cases, seeded re-rendering, LPIPS null path, and task=eval."""

from __future__ import annotations

import json
import logging
import math

import pytest
import torch

from nfp import registry
from nfp.app import runner as app
from nfp.app.loading import compose_config
from nfp.errors import InputError, NfpError
from nfp.evaluation.protocol import Scene
from nfp.evaluation.testset import evaluate
from nfp.physics.metrics import RENDER_DISTANCE, map_rmse, render_configs
from nfp.physics.svbrdf import SVBRDF
from nfp.plugins import discover

discover()


def material(d: float = 0.5, r: float = 0.4, s: float = 0.04, size: int = 16) -> SVBRDF:
    return SVBRDF.constant(d, r, s, size)


def test_map_rmse_known_cases():
    gt = material()
    assert map_rmse(gt, gt) == {"N": 0.0, "D": 0.0, "R": 0.0, "S": 0.0}
    off = map_rmse(material(d=0.6, r=0.1), gt)
    assert off["D"] == pytest.approx(0.1, abs=1e-6) and off["R"] == pytest.approx(0.3, abs=1e-6)
    shift = torch.tensor([0.2, 0, 0]).view(1, 3, 1, 1)
    tilted = SVBRDF(torch.nn.functional.normalize(gt.n + shift), gt.d, gt.r, gt.s)
    n = tilted.n[0, :, 0, 0]
    want = math.sqrt(((n - torch.tensor([0.0, 0, 1])) / 2).pow(2).sum() / 3)
    assert map_rmse(tilted, gt)["N"] == pytest.approx(want, rel=1e-5)


def test_render_configs_are_seeded_and_on_the_cap():
    a, b, c = render_configs(30, 0, 5), render_configs(30, 0, 5), render_configs(30, 0, 6)
    assert torch.equal(a.lights, b.lights) and torch.equal(a.cameras, b.cameras)
    assert not torch.equal(a.lights, c.lights)
    for p in (a.lights, a.cameras):
        assert p.shape == (30, 3)
        torch.testing.assert_close(p.norm(dim=1), torch.full((30,), RENDER_DISTANCE))
        assert (p[:, 2] / RENDER_DISTANCE >= math.cos(math.radians(60)) - 1e-6).all()
    assert not torch.equal(a.lights, a.cameras)  # drawn independently


def test_render_rmse_zero_for_identical_and_grows_with_error():
    metric = registry.build("metric", {"name": "render_rmse", "n_views": 8})
    gt = material()
    assert metric(gt, gt, 0)["render_rmse"] == 0
    small, large = (metric(material(d=0.5 + e), gt, 0)["render_rmse"] for e in (0.05, 0.2))
    assert 0 < small < large


def test_lpips_is_null_without_weights_and_says_so_once(caplog, monkeypatch, tmp_path):
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    with caplog.at_level(logging.WARNING, logger="nfp.physics.metrics"):
        metric = registry.build("metric", {"name": "lpips", "n_views": 2})
        values = [metric(material(), material(), i)["lpips"] for i in range(3)]
    assert values == [None, None, None]
    assert sum("LPIPS disabled" in r.message for r in caplog.records) == 1
    with pytest.raises(InputError, match="AlexNet weights file not found"):
        registry.build("metric", {"name": "lpips", "weights": str(tmp_path / "absent.pth")})


def test_lpips_with_local_alexnet_weights(tmp_path):
    import torchvision

    path = tmp_path / "alexnet.pth"
    torch.save(torchvision.models.alexnet(weights=None).state_dict(), path)
    metric = registry.build("metric", {"name": "lpips", "weights": str(path), "n_views": 2})
    gt = material(size=64)
    assert metric(gt, gt, 0)["lpips"] == pytest.approx(0, abs=1e-6)
    assert metric(material(d=0.9, r=0.8, size=64), gt, 0)["lpips"] > 0


def tiny_cfg(*extra: str):
    return compose_config(["task=eval", "eval.resolution=32", "data.test_size=3",
                           "metrics.render_rmse.n_views=4", *extra])


def test_eval_task_writes_metrics_table_and_grid(tmp_path):
    record = app.run(tiny_cfg("baseline=mean", "baseline.samples=4"), tmp_path)
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["count"] == record["count"] == 3
    assert set(saved["mean"]) == {"N", "D", "R", "S", "render_rmse", "lpips"}
    assert len(saved["per_material"]) == 3 and saved["per_material"][0]["material"]
    table = (tmp_path / "table.md").read_text()
    assert "| baseline=mean | 3 |" in table
    # then one row per material, each column's worst in bold
    rows = [line for line in table.splitlines() if line.startswith(("| 0 |", "| 1 |", "| 2 |"))]
    assert [row.split(" | ")[1] for row in rows] == [m["material"] for m in saved["per_material"]]
    worst = max(saved["per_material"], key=lambda m: m["D"])
    assert f"**{worst['D']:.4f}**" in rows[worst["index"]].split(" | ")[3]
    assert (tmp_path / "grid.png").is_file()


def test_a_failing_material_does_not_lose_the_others(tmp_path):
    cfg = tiny_cfg()
    mean = registry.build("baseline", {"name": "mean", "samples": 2})

    def flaky(scene: Scene) -> SVBRDF:
        if scene.index == 1:
            raise NfpError("registration failed")
        return mean(scene)

    record, _ = evaluate(flaky, "flaky", cfg)
    assert record["count"] == 2 and [f["index"] for f in record["failures"]] == [1]
    assert "registration failed" in record["failures"][0]["error"]


def test_a_model_is_told_the_scenes_distances_and_the_scene_its_shots_positions():
    from nfp.evaluation.protocol import ModelMethod
    from nfp.learn.inference import estimate
    from nfp.learn.model import build_model
    from nfp.physics.render import capture

    torch.manual_seed(0)
    model = build_model(compose_config(["denoiser=none"]))
    gt = registry.build("material", {"name": "procedural", "seed": 5})(1, 32)
    near, far = capture(gt, 2.414).clamp(0, 1), capture(gt, 12.0).clamp(0, 1)
    got = ModelMethod(model)(Scene(0, near, far, 2.414, 12.0, 16.0))
    assert torch.equal(got.d, estimate(model, near, far, 2.414, 12.0).svbrdf.d)
    assert not torch.equal(got.d, estimate(model, near, far, 2.414, 10.0).svbrdf.d)
    cfg = tiny_cfg("eval.inputs=handheld")
    seen = []
    evaluate(lambda scene: seen.append(scene.positions) or scene._material, "positions", cfg)
    assert all(p.shape == (2, 3) for p in seen) and not torch.equal(seen[0], seen[1])
    assert (seen[0][:, 2] - torch.tensor([2.414, 10.0])).abs().max() > 1e-3  # hand-held


def test_optim_baseline_fits_its_inputs():
    from nfp.physics.render import capture

    gt = registry.build("material", {"name": "procedural", "seed": 5})(3, 16)
    near, far = capture(gt, 2.414).clamp(0, 1), capture(gt, 10.0).clamp(0, 1)
    scene = Scene(0, near, far, 2.414, 10.0, 16.0, _material=gt)
    optim = registry.build("baseline", {"name": "optim", "iterations": 150})
    images, pos = optim.targets(scene)
    start = optim.start(scene)
    est = optim(scene).validate("optim estimate")
    before = float(optim.fit_error(start, images, pos, 16.0))
    after = float(optim.fit_error(est, images, pos, 16.0))
    assert after < 0.5 * before
    many = registry.build("baseline", {"name": "optim", "inputs": "near_n", "n": 5,
                                       "iterations": 2})
    assert many.targets(scene)[0].shape == (5, 3, 16, 16)


def test_eval_on_shared_files(deschaintre_files, tmp_path):
    cfg = tiny_cfg("baseline=mean", "baseline.samples=2", "data=deschaintre",
                   f"data.root={deschaintre_files[0].parent}", "data.test_size=2")
    record = app.run(cfg, tmp_path)
    assert record["count"] == 2 and record["per_material"][0]["material"].endswith(".png")


def test_eval_needs_a_method(tmp_path):
    with pytest.raises(NfpError, match="checkpoint=BUNDLE or baseline=NAME"):
        app.run(tiny_cfg(), tmp_path)


def test_eval_reports_the_denoiser_against_its_inputs():
    from nfp.evaluation.protocol import ModelMethod
    from nfp.learn.model import build_model

    cfg = tiny_cfg("eval.inputs=handheld", "data.test_size=2")
    # no denoiser: the "denoised" captures are the noisy ones, so the two columns agree
    method = ModelMethod(build_model(compose_config(["model=small", "denoiser=none"])))
    record, _ = evaluate(method, "identity", cfg)
    for row in record["per_material"]:
        assert row["noisy_rmse"] > 0
        assert row["denoise_rmse"] == pytest.approx(row["noisy_rmse"], rel=1e-6)
    assert {"denoise_rmse", "noisy_rmse"} <= set(record["mean"])
    ideal, _ = evaluate(method, "identity", tiny_cfg("data.test_size=1"))
    # ideal inputs: nothing to denoise, and an identity "denoiser" leaves them as they are
    assert ideal["mean"]["noisy_rmse"] == 0 and ideal["mean"]["denoise_rmse"] == 0


def test_eval_warns_when_its_captures_differ_from_the_models(caplog):
    import logging

    from nfp.app.loading import compose_config
    from nfp.evaluation.protocol import warn_capture_mismatch

    trained = {"near": 2.414, "far": 10.0, "exposure_ratio": 1.0}
    with caplog.at_level(logging.WARNING, logger="nfp.eval"):
        assert not warn_capture_mismatch(compose_config([]), trained, "default")
        assert not caplog.text
        assert warn_capture_mismatch(compose_config(["capture.far=14"]), trained, "default")
    assert "capture.near=2.414, far=14" in caplog.text and "default" in caplog.text
