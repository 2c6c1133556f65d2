"""``benchmarks/height_cue.py``: the relation's K_L against the drawn shot heights."""

from __future__ import annotations

import json
import math
import sys

import pytest

from tests.benchmark_scripts import load_script


@pytest.fixture(scope="module")
def script():
    return load_script("height_cue")


def test_ideal_positions_give_the_nominal_heights_and_ratio(script):
    rows = script.height_rows(["noise.position_scale=0", "noise.snr_scale=0",
                               "relation.window=1"], "val", 3)
    assert len(rows) == 3 and any(r["measured"] for r in rows)
    for r in rows:
        assert (r["z_N"], r["z_F"]) == pytest.approx((2.414, 10.0), abs=1e-3)
        assert r["true_ratio"] == pytest.approx((10.0 / 2.414) ** 2, rel=1e-3)
        if r["measured"]:  # both shots see the centre pixel from the same direction
            assert r["K_L"] == pytest.approx(r["true_ratio"], rel=0.03)


def test_a_measured_k_l_follows_the_drawn_heights(script):
    rows = script.height_rows(["noise.xy_std=0", "noise.snr_scale=0", "relation.window=1"],
                              "val", 6)
    assert any(abs(r["z_N"] - 2.414) > 0.1 for r in rows)  # the heights were drawn
    measured = [r for r in rows if r["measured"]]
    assert measured
    for r in measured:
        assert r["K_L"] == pytest.approx(r["true_ratio"], rel=0.03)


def test_kl_heights_are_the_near_shots_where_k_l_is_measured(script):
    rows = script.height_rows(["noise.xy_std=0", "noise.snr_scale=0", "relation.window=1",
                               "relation.heights=kl"], "val", 6)
    # Some height must come from K_L, or the test below would only see the fallback.
    assert any(r["measured"] and abs(r["h_N"] - 2.414) > 0.05 for r in rows)
    for r in rows:  # h_F is taken as configured: z_N scaled by 10 / z_F
        want = r["z_N"] * 10.0 / r["z_F"] if r["measured"] else 2.414
        if not 0.5 * 2.414 <= want <= 2 * 2.414:  # implausible: the configured height
            want = 2.414
        assert r["h_N"] == pytest.approx(want, rel=0.02)


def test_the_benchmark_writes_its_rows(script, monkeypatch, tmp_path):
    out = tmp_path / "h.json"
    monkeypatch.setattr(sys, "argv", ["height_cue.py", "--split", "val", "--count", "2",
                                      "--set", "noise.xy_std=0", "--json", str(out)])
    script.main()
    record = json.loads(out.read_text())
    assert record["overrides"] == ["noise.xy_std=0"] and len(record["rows"]) == 2


def test_the_height_readout_learns_to_read_the_near_height(script):
    """Trained on 160 hand-held 64-px pairs, the readout's z_N error on 64 other pairs is
    well under that of the nominal h_N (0.38 against 0.78 when written): it reads the
    near photo's falloff, which a net fed the wrong targets or features could not."""
    learn = ["capture.resolution=64", "noise.snr_scale=0"]
    net, h_n, h_f = script.learn_readout(learn, 160, 300)
    cfg = script.compose_config(["task=train", *learn, "data.seed=1"])  # unseen pairs
    errors = script.readout_errors(net, script.dataset(cfg, "train", 64, 64), h_n, h_f)
    assert errors["z_N"] < 0.7 * errors["nominal_z_N"]
    assert set(errors) == {"z_N", "z_F", "nominal_z_N", "nominal_z_F"}


def test_nominal_positions_are_the_readouts_zero():
    import torch

    script = load_script("height_cue")
    pos = torch.tensor([[[0.0, 0.0, 2.414], [0.0, 0.0, 10.0]],
                        [[0.1, 0.0, 4.828], [0.0, 0.0, 10.0]]])
    t = script.readout_targets(pos, 2.414, 10.0)
    assert torch.allclose(t[0], torch.zeros(2))
    assert t[1, 0] == pytest.approx(math.log(2) / script.READOUT_SCALE[0])
