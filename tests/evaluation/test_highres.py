"""``benchmarks/highres.py``: infer.detail's modes scored against the truth above 256 px."""

from __future__ import annotations

import pytest

from nfp.app.loading import load_model
from nfp.learn.detail import DETAILS
from tests.benchmark_scripts import load_script


@pytest.fixture(scope="module")
def script():
    return load_script("highres")


def test_one_material_through_every_mode(script):
    rows = script.score(load_model("default"), "val", 272, 1, "handheld", list(DETAILS),
                        views=1, progress=False)
    assert len(rows) == 1 and "error" not in rows[0]
    for detail in DETAILS:
        figures = rows[0][detail]
        assert all(0 < figures[k] < 1 for k in ("N", "D", "R", "S", "render"))
        assert figures["seconds"] > 0
    # the modes differ: the levels, the band and the edges each act
    assert len({rows[0][d]["D"] for d in DETAILS}) == len(DETAILS)
    text = script.table(rows, list(DETAILS))
    assert text.count("\n") == len(DETAILS) + 1 and "| upsample | 0." in text


def test_a_material_that_failed_is_left_out_of_every_mean(script):
    ok = {d: {"N": 0.02, "D": 0.03, "R": 0.04, "S": 0.05, "render": None, "seconds": 1.0}
          for d in ("guided", "upsample")}
    rows = [{"index": 0, **ok}, {"index": 1, "error": "refused"}]
    assert script.means(rows, "guided")["D"] == 0.03
    text = script.table(rows, ["guided", "upsample"])
    assert "| guided | 0.0200 (1.000) | 0.0300 (1.000)" in text and "| - |" in text
    assert script.table([{"index": 0, "error": "refused"}], ["guided"]).endswith("| - |")


def test_the_grid_shows_the_truth_and_each_mode(script):
    image = script.sheet(load_model("default"), "val", 272, "ideal", ["upsample", "tiles"])
    assert image.ndim == 3 and image.shape[2] == 3
    assert image.shape[0] == 3 * (256 + 22) and image.shape[1] == 5 * 256  # 3 rows, 5 maps
