"""``benchmarks/registration.py``: the flash setup's pairs and a small run of every setup."""

from __future__ import annotations

import json

import numpy as np
import pytest

import nfp.plugins
from nfp import registry
from nfp.app.loading import compose_config
from nfp.capture import registration as R
from tests.benchmark_scripts import load_script


@pytest.fixture(scope="module")
def script():
    nfp.plugins.discover()
    return load_script("registration")


@pytest.mark.parametrize("setup", ["flash", "tilted"])
def test_flash_pairs_carry_their_true_homography(script, setup):
    """A flash pair's far photo, warped by its homography, is the near photo's sample:
    the shading-free structure of both agrees (lighting aside); the tilted setup's
    cameras add perspective to it."""
    material = registry.build("material", {"name": "procedural", "seed": 3})(1, 128)
    cfg = compose_config(["noise=handheld"])
    pair, drawn = script.flash_pair(material, 192, cfg.capture, cfg.noise, [0, 1, 2],
                                    script.FLASH_SETUPS[setup])
    assert (np.abs(pair.H[2, :2]).max() > 1e-5) == (setup == "tilted")
    assert drawn == {} and pair.near.shape == (192, 192, 3) and pair.near.dtype == np.float32
    assert pair.far.shape[0] > 192  # the table around the sample
    warped, valid = R.warp_to_near(pair.far, pair.H, pair.near.shape)
    a, b = R.shading_free(pair.near)[valid], R.shading_free(warped)[valid]
    assert np.corrcoef(a, b)[0, 1] > 0.5


def test_a_small_run_reports_every_setup(script, tmp_path, capsys):
    out = tmp_path / "reg.json"
    report = script.main(["--size", "128", "--trials", "1", "--textures", "1",
                          "--full-size", "256x192", "--shared", str(tmp_path / "none"),
                          "--out", str(out)])
    rows = {(r["method"], r["setup"]): r for r in report["rows"]}
    assert {s for _, s in rows} == set(script.SETUPS)
    flash = rows[("sift", "flash")]
    assert flash["pairs"] == 1 and flash["full_size"]["seconds"] is None
    assert json.loads(out.read_text())["rows"][0]["method"] == report["rows"][0]["method"]
    assert "| sift | flash | 1 |" in capsys.readouterr().out
