"""Command-line tests: ``python -m nfp`` as a user runs it, in this process unless a
process boundary matters (tests/app/cli.py)."""

from __future__ import annotations

import os
import re

import numpy as np
import pytest

from nfp import registry
from nfp.app import runner as app
from nfp.app.loading import compose_config
from nfp.errors import ConfigError, InputError, exit_on_error
from nfp.io import load_maps_folder, read_image, write_png
from nfp.physics.render import capture
from tests.app.cli import REPO, assert_clean_failure, nfp, nfp_subprocess
from tests.app.test_plugins import write_fake_distribution, write_plugin_dir

RENDER_OUTPUTS = ["near.exr", "far.exr", "near.png", "far.png", "relation.exr", "mask.png",
                  "preview.png", "maps/normal.png", "maps/diffuse.png", "maps/roughness.png",
                  "maps/specular.png"]


def test_render_shared_file(deschaintre_files, tmp_path):
    out = tmp_path / "out"
    res = nfp("task=render", f"input.maps='{deschaintre_files[0]}'", f"hydra.run.dir={out}")
    assert res.returncode == 0, res.stderr
    for rel in RENDER_OUTPUTS:
        assert (out / rel).is_file(), rel
    assert (out / "config_resolved.yaml").is_file()
    assert not list(out.glob(".staging-*"))
    near, far = read_image(out / "near.exr"), read_image(out / "far.exr")
    assert near.shape == far.shape == (256, 256, 3)
    assert near.max() > 1.0  # linear, not clipped
    assert read_image(out / "relation.exr").shape == (256, 256, 1)
    assert read_image(out / "preview.png").shape[2] == 3
    # The LDR capture is the clipped EXR with gamma 2.2.
    ldr = read_image(out / "near.png")
    np.testing.assert_allclose(ldr, np.clip(near, 0, 1) ** (1 / 2.2), atol=1e-4)


def test_render_procedural_matches_its_saved_maps(tmp_path):
    out = tmp_path / "out"
    res = nfp("task=render", "material.seed=3", "capture.resolution=64", f"hydra.run.dir={out}")
    assert res.returncode == 0, res.stderr
    maps = load_maps_folder(out / "maps")
    near = read_image(out / "near.exr")
    again = capture(maps, 2.414)[0].permute(1, 2, 0).numpy()
    # The saved maps are 16-bit PNGs: re-rendering them reproduces the capture.
    rel = np.abs(again - near) / np.maximum(near, 1e-3)
    assert np.median(rel) < 1e-3 and rel.max() < 0.05


def test_demo_is_the_default(tmp_path):
    out = tmp_path / "demo"
    res = nfp(f"hydra.run.dir={out}", "capture.resolution=64")
    assert res.returncode == 0, res.stderr
    assert "outputs:" in res.stdout and (out / "preview.png").is_file()


def test_a_run_never_overwrites_an_earlier_one(tmp_path):
    out = tmp_path / "out"
    assert nfp("task=render", "capture.resolution=32", "material.seed=3",
               f"hydra.run.dir={out}").returncode == 0
    before = (out / "near.exr").read_bytes()
    res = nfp("task=render", "capture.resolution=32", "material.seed=9", f"hydra.run.dir={out}")
    assert_clean_failure(res, "already exists from an earlier run")
    assert (out / "near.exr").read_bytes() == before
    # ... refused before anything is written: the earlier run's config is as it was
    assert "seed: 3" in (out / "config_resolved.yaml").read_text()
    assert "material.seed=3" in (out / ".hydra" / "overrides.yaml").read_text()


@pytest.mark.parametrize("case", ["missing", "truncated", "four_panels", "too_small"])
def test_bad_inputs_fail_with_one_clear_line(case, tmp_path):
    gen = np.random.default_rng(0)
    bad = tmp_path / f"{case};x.png"
    panels = np.concatenate([gen.random((128, 128, 3))] * 5, axis=1)
    if case == "truncated":
        write_png(bad, panels)
        bad.write_bytes(bad.read_bytes()[: bad.stat().st_size // 2])
        needles = ("truncated",)
    elif case == "four_panels":
        write_png(bad, panels[:, : 4 * 128])
        needles = ("5 square panels",)
    elif case == "too_small":
        write_png(bad, panels)
        needles = ("smaller than capture.resolution=256", "input.resize=true")
    else:
        needles = ("no such file or folder",)
    out = tmp_path / "out"
    res = nfp("task=render", f"input.maps='{bad}'", f"hydra.run.dir={out}")
    assert_clean_failure(res, str(bad), *needles)
    for rel in RENDER_OUTPUTS:
        assert not (out / rel).exists()


def test_too_small_resized_on_request(tmp_path):
    src = tmp_path / "small.png"
    gen = np.random.default_rng(1)
    normal = np.concatenate([gen.random((64, 64, 2)) * 0.2 + 0.4, np.ones((64, 64, 1))], axis=2)
    write_png(src, np.concatenate([gen.random((64, 64, 3)), normal, *[gen.random((64, 64, 3))] * 3],
                                  axis=1))
    res = nfp("task=render", f"input.maps={src}", "input.resize=true", "capture.resolution=128",
              f"hydra.run.dir={tmp_path / 'out'}")
    assert res.returncode == 0, res.stderr
    assert read_image(tmp_path / "out" / "near.exr").shape == (128, 128, 3)


def test_typo_in_override_names_the_key(tmp_path):
    res = nfp("capture.nearr=3", f"hydra.run.dir={tmp_path}")
    assert res.returncode != 0 and "nearr" in res.stderr
    res = nfp("relation.kll=auto", f"hydra.run.dir={tmp_path}")
    assert res.returncode != 0 and "relation.kll" in res.stderr
    # Forcing a new key past Hydra (+key) still fails, at the plugin's signature.
    res = nfp("task=render", "+relation.kll=auto", f"hydra.run.dir={tmp_path}")
    assert_clean_failure(res, "kll", "relation=exact")


def test_unknown_key_of_a_typed_section_is_one_line(tmp_path):
    """Typed sections refuse a misspelled key, also when forced with +, naming the closest."""
    res = nfp("train.lr_mn=1e-4", f"hydra.run.dir={tmp_path / 'a'}")
    assert_clean_failure(res, "unknown key 'train.lr_mn'", "TrainConfig", "did you mean 'lr_min'")
    res = nfp("+data.batchsize=3", f"hydra.run.dir={tmp_path / 'b'}")
    assert_clean_failure(res, "data (DataConfig) has no 'batchsize'", "'batch_size'")
    res = nfp("-m", "infer.tyle=64,128", f"hydra.sweep.dir={tmp_path / 'c'}")
    assert_clean_failure(res, "infer (InferConfig) has no 'tyle'", "'tile'")
    assert not any(tmp_path.iterdir())


def test_help_lists_the_groups():
    res = nfp_subprocess("--help")
    assert res.returncode == 0
    for group in ("task:", "capture:", "material:", "relation:", "noise:", "experiment:"):
        assert group in res.stdout, group


def test_experiment_overlay(tmp_path):
    res = nfp("+experiment=real_setup", "--cfg", "job")
    assert res.returncode == 0, res.stderr
    assert "near: 4.0" in res.stdout and "window: 20" in res.stdout


def test_plugin_folder_selectable_from_cli(tmp_path):
    root = write_plugin_dir(tmp_path / "myplugins", "tmp_constant_cli")
    out = tmp_path / "out"
    try:
        res = nfp("task=render", "relation=tmp_constant_cli", f"plugin_dirs=[{root}]",
                  "capture.resolution=32", f"hydra.run.dir={out}")
        assert res.returncode == 0, res.stderr
        np.testing.assert_allclose(read_image(out / "relation.exr"), 0.25)
        listing = nfp("task=plugins", f"plugin_dirs=[{root}]", f"hydra.run.dir={tmp_path / 'ls'}")
        assert listing.returncode == 0, listing.stderr
        line = next(x for x in listing.stdout.splitlines() if "tmp_constant_cli" in x)
        assert line.split()[0] == "relation" and f"dir:{root.resolve()}" in line
    finally:
        registry.registry("relation").unregister("tmp_constant_cli")
    # Also through the environment variable (a fresh interpreter: nothing loaded yet).
    res = nfp_subprocess("task=render", "relation=tmp_constant_cli", "capture.resolution=16",
                         f"hydra.run.dir={tmp_path / 'env'}", env={"NFP_PLUGIN_DIRS": str(root)})
    assert res.returncode == 0, res.stderr


def test_installed_entry_point_plugin_selectable_from_cli(tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    write_fake_distribution(site, "nfp_fake_cli")
    env = {"PYTHONPATH": os.pathsep.join([str(site), str(REPO)])}
    listing = nfp_subprocess("task=plugins", f"hydra.run.dir={tmp_path / 'ls'}", env=env)
    assert listing.returncode == 0, listing.stderr
    line = next(x for x in listing.stdout.splitlines() if "ep_shift" in x)
    assert line.split()[:2] == ["noise", "ep_shift"] and "entrypoint:nfp_fake_cli:fake" in line
    composed = nfp_subprocess("noise=ep_shift", "noise.offset=0.3", "--cfg", "job", env=env)
    assert composed.returncode == 0, composed.stderr
    assert "name: ep_shift" in composed.stdout and "offset: 0.3" in composed.stdout


def test_multirun_sweep_on_capture_distance(tmp_path):
    sweep = tmp_path / "sweep"
    res = nfp("-m", "task=render", "capture.resolution=16", "capture.far=6,8",
              f"hydra.sweep.dir={sweep}")
    assert res.returncode == 0, res.stderr
    runs = sorted(p for p in sweep.iterdir() if p.is_dir())
    assert [p.name for p in runs] == ["0", "1"]
    fars = [float(read_image(p / "far.exr").mean()) for p in runs]
    assert fars[0] > fars[1]  # the flash at 6 lights the sample more than at 8
    for p in runs:
        assert "far: " in (p / "config_resolved.yaml").read_text()


def test_a_capture_distance_of_zero_is_one_line(tmp_path):
    out = tmp_path / "out"
    res = nfp("task=render", "capture.near=0", "capture.resolution=32", f"hydra.run.dir={out}")
    assert_clean_failure(res, "capture.near=0 and capture.far=10", "0 < capture.near < capture.far")
    assert not (out / "config_resolved.yaml").exists() and not (out / "near.exr").exists()


@pytest.mark.parametrize("task", ["render", "infer", "train"])
@pytest.mark.parametrize("distances", [["capture.near=-1"], ["capture.near=12", "capture.far=4"],
                                       ["capture.far=2.414"]])
def test_impossible_capture_distances_stop_every_task(task, distances, tmp_path):
    cfg = compose_config([f"task={task}", *distances, "trainer.max_steps=1"])
    with pytest.raises(ConfigError, match=r"0 < capture\.near < capture\.far"):
        app.run(cfg, tmp_path / "out")
    assert not (tmp_path / "out").exists()  # refused before anything is written


def test_unquoted_semicolon_gets_a_hint():
    from nfp.__main__ import unquoted_semicolons

    hint = unquoted_semicolons(["task=render", "input.maps=0001;a;b.png"])
    assert hint is not None and "\"input.maps='0001;a;b.png'\"" in hint
    assert unquoted_semicolons(["input.maps='0001;a;b.png'", "capture.far=8"]) is None


def test_console_shows_the_resolved_config_only_when_verbose(tmp_path, caplog):
    import logging

    for verbose in (False, True):
        caplog.clear()
        with caplog.at_level(logging.INFO, logger="nfp"):
            app.run(compose_config(["task=plugins", f"verbose={verbose}"]), tmp_path / str(verbose))
        assert ("resolved config" in caplog.text) == verbose
        assert (tmp_path / str(verbose) / "config_resolved.yaml").is_file()


def test_a_refused_rerun_leaves_the_earlier_config(tmp_path):
    """Tasks without a preflight of their own (here task=plan) refuse an earlier run's
    folder before rewriting its config_resolved.yaml."""
    app.run(compose_config(["task=plan", "camera.fov=79"]), tmp_path)
    before = (tmp_path / "config_resolved.yaml").read_bytes()
    with pytest.raises(ConfigError, match="holds an earlier run"):
        app.run(compose_config(["task=plan", "camera.fov=60"]), tmp_path)
    assert (tmp_path / "config_resolved.yaml").read_bytes() == before


def test_scripts_report_a_user_error_in_one_line_and_keep_bugs_tracebacks(capsys):
    def bad_file() -> None:
        raise InputError("x.png", "is not an image")

    with pytest.raises(SystemExit) as stop:
        exit_on_error("bench", bad_file)
    assert stop.value.code == 2
    assert capsys.readouterr().err == "bench: error: x.png: is not an image\n"

    def bug() -> None:
        raise KeyError("k")

    with pytest.raises(KeyError):
        exit_on_error("bench", bug)


def test_capture_gap_refuses_unknown_plugins_and_an_empty_folder(tmp_path):
    from nfp.registry import UnknownPluginError
    from tests.benchmark_scripts import load_script

    gap = load_script("capture_gap")
    with pytest.raises(UnknownPluginError, match=r"known refiner plugins: .*maps"):
        gap.main(["--data", str(tmp_path), "--refiner", "nosuch"])
    with pytest.raises(UnknownPluginError, match=r"known registration plugins: auto, "):
        gap.main(["--data", str(tmp_path), "--registration", "nosuch"])
    with pytest.raises(InputError, match=re.escape(f"{tmp_path}: has no .png materials")):
        gap.main(["--data", str(tmp_path), "--out", str(tmp_path / "gap.json")])
    assert not (tmp_path / "gap.json").exists()
