"""``task=infer`` and ``task=register`` end to end on simulated hand-held photos."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from nfp import app, registry
from nfp.errors import ConfigError, NfpError
from nfp.io import read_image
from nfp.model import build_model, compose_config, save_bundle
from nfp.plugins import discover
from nfp.registration import corner_error
from nfp.simulate import handheld_photos
from tests.test_cli import assert_clean_failure, nfp

discover()
MAP_FILES = [f"{m}.{ext}" for m in ("normal", "diffuse", "roughness", "specular")
             for ext in ("png", "exr")]
OUTPUTS = [*MAP_FILES, "normal_directx.png", "preview.png", "overlay.png", "report.json",
           "material.gltf", "viewer.html"]


def save_rgb(path: Path, image: np.ndarray) -> Path:
    cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    return path


def material(seed: int = 5, kind: str = "bricks", size: int = 256):
    return registry.build("material", {"name": "procedural", "seed": seed,
                                       "kinds": [kind]})(0, size)


@pytest.fixture(scope="module")
def bundle(tmp_path_factory) -> Path:
    """A randomly initialised default-architecture model (the pipeline, not its quality)."""
    torch.manual_seed(0)
    folder = tmp_path_factory.mktemp("bundle")
    save_bundle(build_model(compose_config()), folder)
    return folder


@pytest.fixture(scope="module")
def pair(tmp_path_factory) -> tuple[Path, Path, np.ndarray]:
    folder = tmp_path_factory.mktemp("pair")
    sim = handheld_photos(material(), 2.414, 10.0, seed=1)
    return (*sim.save(folder), sim.H)


def infer(out: Path, *overrides: str):
    cfg = compose_config(["task=infer", *overrides])
    return app.run(cfg, out)


def test_infer_writes_every_output(bundle, pair, tmp_path):
    near, far, H_true = pair
    out = tmp_path / "out"
    report = infer(out, f"input.near={near}", f"input.far={far}", f"checkpoint={bundle}")
    for name in OUTPUTS:
        assert (out / name).is_file(), name
    reg = report["registration"]
    assert corner_error(np.array(reg["H"]), H_true, (256, 256)) < 1.0
    saved = json.loads((out / "report.json").read_text())
    assert saved["quality"]["checks"] and saved["timings"]["total_s"] > 0
    assert saved["capture"]["exposure_ratio"] == pytest.approx(1 / 8)
    assert saved["capture"]["exposure_ratio_source"].startswith("EXIF")
    gl, dx = read_image(out / "normal.png"), read_image(out / "normal_directx.png")
    np.testing.assert_allclose(dx[..., 1], 1 - gl[..., 1], atol=2 / 65535)
    np.testing.assert_allclose(dx[..., [0, 2]], gl[..., [0, 2]], atol=0)
    assert read_image(out / "diffuse.png").shape == (256, 256, 3)


def test_tiled_inference_at_a_higher_resolution(bundle, pair, tmp_path):
    near, far, _ = pair
    out = tmp_path / "big"
    infer(out, f"input.near={near}", f"input.far={far}", f"checkpoint={bundle}",
          "infer.resolution=384", "infer.tile=128", "infer.exporters=[]")
    assert read_image(out / "roughness.png").shape[:2] == (384, 384)


def test_distances_other_than_the_models_warn_or_refuse(bundle, pair, tmp_path):
    near, far, _ = pair
    args = [f"input.near={near}", f"input.far={far}", f"checkpoint={bundle}",
            "capture=real", "infer.exporters=[]"]
    report = infer(tmp_path / "warn", *args)
    assert any("trained for h_N=2.414" in n for n in report["notes"])
    with pytest.raises(ConfigError, match=r"infer\.strict"):
        infer(tmp_path / "strict", *args, "infer.strict=true")


def test_batch_skips_done_items_and_isolates_failures(bundle, pair, tmp_path):
    near, far, _ = pair
    root = tmp_path / "pairs"
    for name in ("a", "b"):
        (root / name).mkdir(parents=True)
        (root / name / "near.jpg").write_bytes(near.read_bytes())
        (root / name / "far.jpg").write_bytes(far.read_bytes())
    (root / "c").mkdir()
    (root / "c" / "near.jpg").write_bytes(near.read_bytes())
    save_rgb(root / "c" / "far.png", np.zeros((64, 64, 3), np.uint8))
    out = tmp_path / "out"
    args = [f"input.dir={root}", f"checkpoint={bundle}", "infer.exporters=[]"]
    with pytest.raises(NfpError, match="1 pair"):
        infer(out, *args)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["done"] == ["a", "b"] and list(summary["failed"]) == ["c"]
    assert "black" in summary["failed"]["c"]
    (root / "c" / "far.png").unlink()
    (root / "c" / "far.jpg").write_bytes(far.read_bytes())
    infer(out, *args)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["skipped"] == ["a", "b"] and summary["done"] == ["c"]


def test_register_task_writes_the_homography(pair, tmp_path):
    near, far, H_true = pair
    out = tmp_path / "reg"
    app.run(compose_config(["task=register", f"input.near={near}", f"input.far={far}"]), out)
    data = json.loads((out / "homography.json").read_text())
    assert {"H", "method", "inliers", "rmse_px"} <= data.keys() and data["method"] == "sift"
    assert corner_error(np.array(data["H"]), H_true, (256, 256)) < 1.0
    assert read_image(out / "far_registered.png").shape == (256, 256, 3)
    assert (out / "overlay.png").is_file()


def bad_case(case: str, near: Path, far: Path, tmp: Path) -> tuple[Path, Path, str]:
    """Photos for one bad-input case and a word the error must contain."""
    if case == "missing":
        return tmp / "nope.jpg", far, "file not found"
    if case == "truncated":
        cut = tmp / "cut.jpg"
        cut.write_bytes(far.read_bytes()[:300])
        return near, cut, "cut.jpg"
    if case == "saturated":
        return save_rgb(tmp / "white.png", np.full((256, 256, 3), 255, np.uint8)), far, \
            "over-exposed"
    if case == "black":
        return near, save_rgb(tmp / "black.png", np.zeros((480, 640, 3), np.uint8)), "black"
    if case == "unregistrable":
        flat = np.full((480, 640, 3), 120, np.uint8)
        flat += np.random.default_rng(0).integers(0, 3, flat.shape, dtype=np.uint8)
        return near, save_rgb(tmp / "flat.png", flat), "cannot be registered"
    other = handheld_photos(material(9, "wood"), 2.414, 10.0, seed=2)
    return near, save_rgb(tmp / "other.jpg", other.far), "other.jpg"


@pytest.mark.parametrize("case", ["missing", "truncated", "saturated", "black", "unregistrable",
                                  "different_material"])
def test_bad_captures_fail_with_one_clear_line(case, bundle, pair, tmp_path):
    near, far, _ = pair
    n, f, needle = bad_case(case, near, far, tmp_path)
    res = nfp("task=infer", f"input.near={n}", f"input.far={f}", f"checkpoint={bundle}",
              f"hydra.run.dir={tmp_path / 'out'}")
    assert_clean_failure(res, needle)
    assert not (tmp_path / "out" / "report.json").exists()


def test_released_weights_load_through_the_reference_predictor(pair, tmp_path):
    """A release-format checkpoint ({"params": ...}, module. prefixes) of the real model."""
    near, far, _ = pair
    overrides = ["predictor=nfplight_reference", "predictor.variant=real", "relation=reference",
                 "model=paper", "denoiser=none"]
    torch.manual_seed(0)
    net = build_model(compose_config(overrides)).predictor.net
    fake = tmp_path / "net_g_real.pth"
    torch.save({"params": {f"module.{k}": v for k, v in net.state_dict().items()}}, fake)
    report = infer(tmp_path / "out", f"input.near={near}", f"input.far={far}",
                   f"checkpoint={fake}", "infer.exporters=[]", *overrides)
    assert report["model"]["checkpoint"] == str(fake)
    assert (tmp_path / "out" / "specular.png").is_file()


def test_unknown_checkpoint_lists_the_shipped_models(pair, tmp_path):
    near, far, _ = pair
    with pytest.raises(NfpError, match="checkpoint not found") as err:
        infer(tmp_path / "out", f"input.near={near}", f"input.far={far}",
              "checkpoint=predictr_only")
    assert "shipped models: default, predictor_only" in str(err.value)
