"""``benchmarks/handheld_gap.py``: a model's hand-held gap, each part of the noise alone."""

from __future__ import annotations

import json
import sys

import pytest
import torch

from tests.benchmark_scripts import load_script


@pytest.fixture(scope="module")
def script():
    return load_script("handheld_gap")


def test_a_part_set_to_zero_scores_as_ideal_and_the_others_do_not(script):
    # With the sideways offsets off as well, the height factor has no offsets and no
    # noise left: its captures are the ideal ones. The image noise alone is not.
    scores = script.gap("default", ["ideal", "z", "noise"], "val", 1, ["noise.xy_std=0",
                                                                       "noise.z_std=0"])
    for k in script.FIGURES:
        assert scores["z"][k] == pytest.approx(scores["ideal"][k], rel=1e-6)
    assert any(scores["noise"][k] != pytest.approx(scores["ideal"][k], rel=1e-4)
               for k in script.FIGURES)
    assert scores["ideal"]["count"] == 1


def test_the_table_gives_ratios_to_ideal_and_marks_those_over_the_criterion(script):
    one = dict.fromkeys(script.FIGURES, 0.02)
    text = script.table({"ideal": one, "z": {**one, "R": 0.024}, "xy": {**one, "R": 0.022}})
    z_row = next(line for line in text.splitlines() if line.startswith("| z |"))
    xy_row = next(line for line in text.splitlines() if line.startswith("| xy |"))
    assert "0.0240 (**1.200**)" in z_row and "0.0220 (1.100)" in xy_row
    assert "(" not in next(line for line in text.splitlines() if line.startswith("| ideal |"))


def test_the_benchmark_writes_its_scores(script, monkeypatch, tmp_path, capsys):
    out = tmp_path / "gap.json"
    monkeypatch.setattr(sys, "argv", ["handheld_gap.py", "--count", "1", "--factors", "ideal",
                                      "xy", "--json", str(out)])
    script.main()
    record = json.loads(out.read_text())
    assert set(record["scores"]) == {"ideal", "xy"} and record["count"] == 1
    assert "| xy |" in capsys.readouterr().out


def test_the_far_height_oracle_tells_the_model_each_far_shots_height(script):
    # Without height offsets the far shots are at the nominal height: telling it changes
    # nothing. With them it does.
    flat = script.gap("default", ["handheld", "far_height"], "val", 1, ["noise.z_std=0"])
    for k in script.FIGURES:
        assert flat["far_height"][k] == pytest.approx(flat["handheld"][k], rel=1e-6)
    moved = script.gap("default", ["handheld", "far_height"], "val", 1, [])
    assert any(moved["far_height"][k] != pytest.approx(moved["handheld"][k], rel=1e-4)
               for k in script.FIGURES)


def test_the_far_height_oracle_needs_the_shots_positions(script):
    from nfp.app.loading import load_model
    from nfp.errors import NfpError
    from nfp.evaluation.protocol import Scene

    near = far = torch.full((1, 3, 8, 8), 0.2)
    with pytest.raises(NfpError, match="positions"):
        script.KnownFarHeight(load_model("default"))(Scene(0, near, far, 2.414, 10.0, 16.0))


def test_a_measured_far_height_is_the_true_one_times_a_seeded_error(script):
    from nfp.app.loading import load_model
    from nfp.errors import NfpError
    from nfp.evaluation.protocol import Scene

    model = load_model("default")
    near = far = torch.full((1, 3, 8, 8), 0.2)
    positions = torch.tensor([[0.0, 0.0, 2.0], [0.1, 0.0, 11.0]])
    scenes = [Scene(i, near, far, 2.414, 10.0, 16.0, positions=positions) for i in (0, 1)]
    exact = script.KnownFarHeight(model)
    assert exact.distances(scenes[0]) == (2.414, pytest.approx(11.0))
    noisy = script.KnownFarHeight(model, 0.05)
    told = [noisy.distances(s)[1] for s in scenes]
    assert told == [script.KnownFarHeight(model, 0.05).distances(s)[1] for s in scenes]
    assert told[0] != told[1] and all(abs(t / 11.0 - 1) < 0.25 for t in told)
    with pytest.raises(NfpError, match=">= 0"):
        script.KnownFarHeight(model, -0.1)
