"""``benchmarks/measured_heights.py``: measured shot heights on simulated phone pairs."""

from __future__ import annotations

import pytest

from tests.benchmark_scripts import load_script


@pytest.fixture(scope="module")
def script():
    return load_script("measured_heights")


def test_one_material_through_every_mode(script):
    rows = script.run("default", 1, 0.6, 0.0, [], split="val")
    assert len(rows) == 2 * len(script.MODES) and not any("error" in r for r in rows)
    by = {(r["inputs"], r["mode"]): r for r in rows}
    true = by["handheld", "auto"]["true"]
    # the simulated far camera's focal length is the one its EXIF records: its height
    # comes back exactly; the near one carries the rounding of the near focal length
    assert by["handheld", "auto"]["used"][1] == pytest.approx(true[1], rel=1e-6)
    assert by["handheld", "auto"]["used"][0] == pytest.approx(true[0], rel=0.03)
    assert by["handheld", "far"]["used"] == [2.414, pytest.approx(true[1], rel=1e-6)]
    assert by["handheld", "declared"]["used"] == [2.414, 10.0]
    assert all(0 < r["R"] < 1 for r in rows)


def test_a_material_that_failed_anywhere_leaves_every_row(script):
    def row(index, inputs, mode, r, **extra):
        return {"index": index, "inputs": inputs, "mode": mode, "true": [2.0, 10.0],
                "used": [2.0, 11.0], "N": r, "D": r, "R": r, "S": r, "render_rmse": r,
                **extra}

    rows = [row(0, "ideal", "auto", 0.02), row(0, "handheld", "auto", 0.03),
            row(1, "ideal", "auto", 0.5),
            {"index": 1, "inputs": "handheld", "mode": "auto", "error": "refused"}]
    cells = script.summary(rows)
    assert cells["ideal/auto"]["count"] == 1 and cells["ideal/auto"]["R"] == 0.02
    assert cells["handheld/auto"]["far_error"] == pytest.approx(0.1)
    text = script.table(cells)
    assert "0.0300 (**1.500**)" in text
