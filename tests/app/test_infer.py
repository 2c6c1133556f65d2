"""``task=infer`` and ``task=register`` end to end on simulated hand-held photos."""

from __future__ import annotations

import contextlib
import json
import re
import socket
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

import nfp.io.outputs as staged_outputs
from nfp import registry
from nfp.app import runner as app
from nfp.app.loading import compose_config, load_checkpoint
from nfp.app.tasks.infer import CORE_OUTPUTS, check_distances, infer_preflight
from nfp.capture.registration import corner_error
from nfp.errors import ConfigError, InputError, NfpError
from nfp.io import read_image, write_exr, write_png
from nfp.learn.model import build_model, save_bundle
from nfp.learn.nets.nafnet import NAFUNet
from nfp.physics.render import capture_pair, to_ldr
from nfp.plugins import discover
from nfp.testing.simulate import handheld_photos
from tests.app.cli import assert_clean_failure, nfp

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
    order = next(c for c in saved["quality"]["checks"] if c["name"] == "near_far_order")
    assert order["level"] == "ok" and order["value"] > 0.5  # a hand-held pair is in order
    assert saved["capture"]["exposure_ratio"] == pytest.approx(1 / 8)
    assert saved["h_near_used"] == pytest.approx(2.414)  # the bundle's nominal heights
    # the simulated photos of a textured sample do not clip: infer.fill (the default)
    # changes nothing, and they are not taken for a uniform sample's
    assert saved["fill"] == {"mode": "uniform", "filled_fraction": 0.0,
                             "recoloured_fraction": 0.0, "uniform": None}
    assert saved["capture"]["exposure_ratio_source"].startswith("EXIF")
    gl, dx = read_image(out / "normal.png"), read_image(out / "normal_directx.png")
    np.testing.assert_allclose(dx[..., 1], 1 - gl[..., 1], atol=2 / 65535)
    np.testing.assert_allclose(dx[..., [0, 2]], gl[..., [0, 2]], atol=0)
    assert read_image(out / "diffuse.png").shape == (256, 256, 3)


def test_the_shots_heights_are_measured_where_the_photos_tell_them(bundle, pair, tmp_path):
    # A far shot from 8 (the model's is 10), framed by a camera with 2x zoom and EXIF
    # focal lengths: the heights come from the photos, and the far photo is scaled to the
    # model's far height by them. The simulated pair without focal lengths keeps the
    # declared heights and says why.
    sim = handheld_photos(material(), 2.414, 8.0, seed=3, zoom=2.0)
    near, far = sim.save(tmp_path)
    args = [f"checkpoint={bundle}", "infer.exporters=[]"]
    report = infer(tmp_path / "measured", f"input.near={near}", f"input.far={far}", *args)
    cap = report["capture"]
    assert cap["heights"]["source"].startswith("EXIF")
    assert cap["near"] == pytest.approx(2.414, rel=0.03)
    assert cap["far"] == pytest.approx(8.0, rel=0.03)
    assert report["far_gain"] == pytest.approx(cap["exposure_ratio"] * (cap["far"] / 10) ** 2)
    check = next(c for c in report["quality"]["checks"] if c["name"] == "shot_heights")
    assert check["level"] == "ok" and check["value"] == pytest.approx(10 / cap["far"])
    declared = infer(tmp_path / "declared", f"input.near={near}", f"input.far={far}", *args,
                     "infer.heights=declared")["capture"]
    assert (declared["near"], declared["far"]) == (2.414, 10.0)
    plain_near, plain_far, _ = pair
    plain = infer(tmp_path / "plain", f"input.near={plain_near}", f"input.far={plain_far}",
                  *args)["capture"]
    assert (plain["near"], plain["far"]) == (2.414, 10.0)
    assert "no EXIF 35-mm equivalent focal length" in plain["heights"]["source"]
    # a far shot from 6: a warning, and with infer.strict a refusal naming the photo
    low = tmp_path / "low"
    low.mkdir()
    low_near, low_far = handheld_photos(material(), 2.414, 6.0, seed=3, zoom=1.5).save(low)
    warned = infer(tmp_path / "low_out", f"input.near={low_near}", f"input.far={low_far}",
                   *args)
    check = next(c for c in warned["quality"]["checks"] if c["name"] == "shot_heights")
    assert check["level"] == "warn" and "far shot" in check["message"]
    with pytest.raises(InputError, match=r"near\.jpg.*far shot.*infer\.strict"):
        infer(tmp_path / "strict_out", f"input.near={low_near}", f"input.far={low_far}",
              *args, "infer.strict=true")
    # a typo is refused before the run starts (no model, no registration)
    typo = compose_config(["task=infer", f"input.near={low_near}", f"input.far={low_far}",
                           "infer.heights=exif"])
    with pytest.raises(ConfigError, match=r"infer\.heights"):
        infer_preflight(typo, tmp_path / "typo")


def test_maps_at_a_higher_resolution_or_the_photos_own(bundle, pair, tmp_path):
    near, far, _ = pair
    out = tmp_path / "big"
    big = infer(out, f"input.near={near}", f"input.far={far}", f"checkpoint={bundle}",
                "infer.resolution=384", "infer.tile=128", "infer.exporters=[]")
    assert read_image(out / "roughness.png").shape[:2] == (384, 384)
    assert big["detail"] == {"mode": "guided", "trained_resolution": 256, "used": True}
    # native: the material square's own side (the simulated near photo's 256 px)
    own = infer(tmp_path / "own", f"input.near={near}", f"input.far={far}",
                f"checkpoint={bundle}", "infer.resolution=native", "infer.exporters=[]")
    side = own["material_square_px"]["side"]
    assert read_image(tmp_path / "own" / "roughness.png").shape[:2] == (side, side)
    assert own["capture"]["resolution"] == side and own["detail"]["used"] is False


def test_distances_other_than_the_models_warn_or_refuse(bundle, pair, tmp_path):
    near, far, _ = pair
    args = [f"input.near={near}", f"input.far={far}", f"checkpoint={bundle}",
            "capture=real", "infer.exporters=[]"]
    report = infer(tmp_path / "warn", *args)
    assert any("trained for h_N=2.414" in n for n in report["notes"])
    with pytest.raises(ConfigError, match=r"infer\.strict"):  # declared: before any pair
        infer(tmp_path / "strict", *args, "infer.heights=declared", "infer.strict=true")
    # auto: a pair whose photos do not give the heights falls back to the declared ones,
    # and is refused; one whose photos give them is not
    with pytest.raises(InputError, match=r"near\.jpg.*trained for h_N=2\.414.*infer\.strict"):
        infer(tmp_path / "strict_auto", *args, "infer.strict=true")
    framed = tmp_path / "framed"
    framed.mkdir()
    f_near, f_far = handheld_photos(material(), 2.414, 10.0, seed=3, zoom=2.0).save(framed)
    kept = infer(tmp_path / "strict_measured", f"input.near={f_near}", f"input.far={f_far}",
                 *args[2:], "infer.strict=true")
    assert kept["capture"]["heights"]["source"].startswith("EXIF")
    # measured heights do not use the declared ones: no warning, nothing to refuse; with
    # auto they are the fallback, and the warning says so
    model = load_checkpoint(compose_config([f"checkpoint={bundle}"]))
    measured = compose_config(["task=infer", "capture=real", "infer.heights=measured",
                               "infer.strict=true"])
    assert check_distances(model, measured) == []
    assert "infer.heights=auto" in report["notes"][0]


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
    assert data["heights"] is None and "focal length" in data["heights_note"]


def test_register_task_reports_the_shot_heights_it_measures(tmp_path, capsys):
    sim = handheld_photos(material(), 2.414, 8.0, seed=3, zoom=2.0)
    near, far = sim.save(tmp_path)
    out = tmp_path / "reg"
    app.run(compose_config(["task=register", f"input.near={near}", f"input.far={far}"]), out)
    heights = json.loads((out / "homography.json").read_text())["heights"]
    assert heights["far"] == pytest.approx(8.0, rel=0.03)
    assert "shot heights: near 2.4" in capsys.readouterr().out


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
    if case in ("empty_jpg", "empty_tif"):
        empty = tmp / f"empty.{case[-3:]}"
        empty.write_bytes(b"")
        return near, empty, f"{empty}: is empty (0 bytes)"
    if case == "cut_exr":
        whole = write_exr(tmp / "whole.exr", read_image(far))
        cut = tmp / "cut.exr"
        cut.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])
        return near, cut, f"{cut}: not a readable image"
    if case == "tiny":
        return save_rgb(tmp / "tiny.png", np.full((16, 16, 3), 128, np.uint8)), far, \
            "the near photo is only 16x16 px"
    other = handheld_photos(material(9, "wood"), 2.414, 10.0, seed=2)
    return near, save_rgb(tmp / "other.jpg", other.far), "other.jpg"


@pytest.mark.parametrize("case", ["missing", "truncated", "saturated", "black", "unregistrable",
                                  "different_material", "empty_jpg", "empty_tif", "cut_exr",
                                  "tiny"])
def test_bad_captures_fail_with_one_clear_line(case, bundle, pair, tmp_path):
    near, far, _ = pair
    n, f, needle = bad_case(case, near, far, tmp_path)
    res = nfp("task=infer", f"input.near={n}", f"input.far={f}", f"checkpoint={bundle}",
              f"hydra.run.dir={tmp_path / 'out'}")
    assert_clean_failure(res, needle)
    assert not (tmp_path / "out" / "report.json").exists()


def test_released_weights_load_through_the_reference_predictor(pair, tmp_path):
    """The release's real model as it ships: ``net_g_real.pth`` ({"params": ...}, module.
    prefixes) and ``net_denoise_real.pth``; the predictor and its variant are read off the
    weights, no other option needed."""
    near, far, _ = pair
    torch.manual_seed(0)
    net = registry.build("predictor", {"name": "nfplight_reference", "variant": "real"}).net
    fake = tmp_path / "net_g_real.pth"
    torch.save({"params": {f"module.{k}": v for k, v in net.state_dict().items()}}, fake)
    denoiser = tmp_path / "net_denoise_real.pth"
    torch.save({"params": NAFUNet(12, 6, compose_config(["model=paper"]).model).state_dict()},
               denoiser)
    report = infer(tmp_path / "out", f"input.near={near}", f"input.far={far}",
                   f"checkpoint={fake}", f"infer.denoiser_weights={denoiser}",
                   "infer.exporters=[]")
    assert report["model"]["checkpoint"] == str(fake)
    assert (tmp_path / "out" / "specular.png").is_file()
    model = load_checkpoint(compose_config([f"checkpoint={fake}",
                                            f"infer.denoiser_weights={denoiser}"]))
    assert model.predictor.variant == "real" and model.config["denoiser"]["name"] == "nafnet"
    torch.testing.assert_close(model.predictor.net.intro_albedo.weight, net.intro_albedo.weight)


def test_unknown_checkpoint_lists_the_shipped_models(pair, tmp_path):
    near, far, _ = pair
    with pytest.raises(NfpError, match="checkpoint not found") as err:
        infer(tmp_path / "out", f"input.near={near}", f"input.far={far}",
              "checkpoint=predictr_only")
    assert "shipped models: default, predictor_only" in str(err.value)


class Killed(BaseException):
    """A kill arriving mid-run (not an Exception: nothing catches it)."""


def batch_root(tmp: Path, near: Path, far: Path, names: tuple[str, ...]) -> Path:
    root = tmp / "pairs"
    for name in names:
        (root / name).mkdir(parents=True)
        (root / name / "near.jpg").write_bytes(near.read_bytes())
        (root / name / "far.jpg").write_bytes(far.read_bytes())
    return root


def test_batch_pairs_appear_whole_and_leftovers_are_redone(bundle, pair, tmp_path, monkeypatch):
    near, far, _ = pair
    root = batch_root(tmp_path, near, far, ("a", "b", "c"))
    (root / "c" / "far.jpg").write_bytes(b"")
    out = tmp_path / "out"
    # Leftovers of runs killed mid-commit by an nfp that moved files one by one: "a" got
    # its report.json but not its maps, "b" some maps but no report.json.
    (out / "a").mkdir(parents=True)
    (out / "a" / "report.json").write_text(json.dumps({"exported": []}))
    (out / "b").mkdir()
    (out / "b" / "diffuse.png").write_bytes(b"half")
    # Staging folders of a killed run (its process is gone) and of an older nfp.
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    for stale in (f".staging-{gone}@{socket.gethostname()}-x1", ".staging-k2j3h4"):
        (out / stale).mkdir()
        (out / stale / "report.json").write_text("{}")
    args = [f"input.dir={root}", f"checkpoint={bundle}", "infer.exporters=[]"]
    with pytest.raises(NfpError, match="1 pair"):
        infer(out, *args)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["done"] == ["a", "b"] and list(summary["failed"]) == ["c"]
    assert f"{root / 'c' / 'far.jpg'}: is empty (0 bytes)" in summary["failed"]["c"]
    for name in ("a", "b"):
        assert all((out / name / f).is_file() for f in (*CORE_OUTPUTS, "report.json"))
    assert (out / "a.incomplete" / "report.json").is_file()  # set aside, not deleted
    assert (out / "b.incomplete" / "diffuse.png").read_bytes() == b"half"
    assert not list(out.glob(".staging-*"))
    # A kill while a pair is being moved into place leaves no part of it behind.
    (root / "c" / "far.jpg").write_bytes(far.read_bytes())
    real_replace = staged_outputs.os.replace
    calls = []

    def replace_then_die(src: object, dst: object) -> None:
        if ".staging-" not in str(dst):  # a move into place, not a write into staging
            calls.append(dst)
            if len(calls) == 3:
                raise Killed
        real_replace(src, dst)
    monkeypatch.setattr(staged_outputs.os, "replace", replace_then_die)
    with contextlib.suppress(Killed):
        infer(out, *args)
    assert not (out / "c").exists() or all((out / "c" / f).is_file() for f in CORE_OUTPUTS)
    monkeypatch.undo()
    infer(out, *args)
    assert all((out / "c" / f).is_file() for f in CORE_OUTPUTS)


def test_refused_rerun_into_an_infer_folder_changes_nothing(pair, tmp_path):
    near, far, _ = pair
    out = tmp_path / "out"
    (out / ".hydra").mkdir(parents=True)
    earlier = {"report.json": "{}", "config_resolved.yaml": "earlier: run\n",
               ".hydra/config.yaml": "earlier: run\n"}
    for name, text in earlier.items():
        (out / name).write_text(text)
    # A checkpoint that does not exist: the refusal must come before the model is loaded.
    res = nfp("task=infer", f"input.near={near}", f"input.far={far}", "checkpoint=/no/bundle",
              f"hydra.run.dir={out}")
    assert_clean_failure(res, f"{out / 'report.json'} already exists from an earlier run")
    assert {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()} == set(earlier) | {
        "__main__.log"}
    for name, text in earlier.items():
        assert (out / name).read_text() == text, name
    fresh = tmp_path / "fresh"  # a run that is not refused still records .hydra/
    assert nfp("task=plugins", f"hydra.run.dir={fresh}").returncode == 0
    assert "task=plugins" in (fresh / ".hydra" / "overrides.yaml").read_text()
    assert all((fresh / ".hydra" / f).is_file() for f in ("config.yaml", "hydra.yaml"))


@pytest.mark.parametrize("case, error, needle", [
    ("dir_missing", InputError, "input.dir not found"),
    ("dir_is_file", InputError, "input.dir is a file"),
    ("resolution_abc", ConfigError, "infer.resolution=abc: expected a whole number"),
    ("resolution_0", ConfigError, "infer.resolution=0: expected a whole number"),
    ("detail_typo", ConfigError, "infer.detail must be one of guided, band, upsample, tiles"),
])
def test_bad_infer_options_are_refused_before_anything_runs(case, error, needle, pair, tmp_path):
    near, far, _ = pair
    overrides = {"dir_missing": [f"input.dir={tmp_path / 'nope'}"],
                 "dir_is_file": [f"input.dir={near}"],
                 "resolution_abc": [f"input.near={near}", f"input.far={far}",
                                    "infer.resolution=abc"],
                 "resolution_0": [f"input.near={near}", f"input.far={far}",
                                  "infer.resolution=0"],
                 "detail_typo": [f"input.near={near}", f"input.far={far}",
                                 "infer.detail=tile"]}[case]
    out = tmp_path / "out"
    with pytest.raises(error, match=re.escape(needle)):
        infer(out, *overrides, "checkpoint=/no/bundle")  # refused before the model loads
    assert not (out / "config_resolved.yaml").exists()


@pytest.fixture(scope="module")
def aligned(tmp_path_factory) -> tuple[Path, Path]:
    """An ideal rendered near/far pair on one pixel grid (16-bit PNGs), as a tripod or a
    pre-rectified data set gives it."""
    folder = tmp_path_factory.mktemp("aligned")
    shots = capture_pair(material(3, "leather"), 2.414, 10.0, 16.0)
    paths = folder / "near.png", folder / "far.png"
    for path, shot in zip(paths, shots, strict=True):
        write_png(path, to_ldr(shot[0], 2.2), bits=16)
    return paths


def test_aligned_pairs_infer_and_swapped_or_identical_pairs_are_errors(bundle, aligned, tmp_path):
    near, far = aligned
    base = [f"checkpoint={bundle}", "infer.exporters=[]"]
    report = infer(tmp_path / "auto", f"input.near={near}", f"input.far={far}",
                   "registration=auto", *base)
    assert report["registration"]["method"] == "none"
    assert report["registration"]["H"] == np.eye(3).tolist()
    order = next(c for c in report["quality"]["checks"] if c["name"] == "near_far_order")
    assert order["level"] == "ok" and order["value"] > 0.7
    with pytest.raises(InputError, match="were near and far swapped"):
        infer(tmp_path / "swapped", f"input.near={far}", f"input.far={near}", "registration=none",
              *base)
    with pytest.raises(InputError, match="the near and far photos are the same image"):
        infer(tmp_path / "twice", f"input.near={near}", f"input.far={near}", *base)
    report = infer(tmp_path / "override", f"input.near={far}", f"input.far={near}",
                   "registration=none", "quality.swap_error=null", *base)
    assert (tmp_path / "override" / "report.json").is_file()
    with pytest.raises(InputError, match="differ in size"):
        infer(tmp_path / "sizes", f"input.near={near}", f"input.far={pair_far_of(far, tmp_path)}",
              "registration=none", *base)


def pair_far_of(far: Path, tmp: Path) -> Path:
    """``far`` cut to 3/4 of its width."""
    img = read_image(far)
    return write_png(tmp / "narrow.png", img[:, : img.shape[1] * 3 // 4], bits=16)



def test_register_refuses_a_tiny_photo_for_its_size(pair, tmp_path):
    _, far, _ = pair
    tiny = save_rgb(tmp_path / "tiny.png", np.full((16, 16, 3), 128, np.uint8))
    with pytest.raises(InputError, match=r"tiny\.png: the near photo is only 16x16 px"):
        app.run(compose_config(["task=register", f"input.near={tiny}", f"input.far={far}"]),
                tmp_path / "out")
