"""JSON records are strict JSON: a value that is not a finite number is written as null."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from nfp.io.records import finite, json_text, write_json


def strict_loads(text: str):
    """``json.loads`` that refuses NaN and the infinities, as a browser's JSON.parse does."""
    def refuse(word: str):
        raise ValueError(f"not strict JSON: {word}")
    return json.loads(text, parse_constant=refuse)


def test_non_finite_numbers_become_null_at_any_depth():
    record = {"kl": {"value": math.nan, "threshold": 3.0},
              "checks": [{"v": math.inf}, (-math.inf, 1.5)], "n": np.float64("nan"), "ok": 2}
    assert finite(record) == {"kl": {"value": None, "threshold": 3.0},
                              "checks": [{"v": None}, [None, 1.5]], "n": None, "ok": 2}
    assert strict_loads(json_text(record))["kl"] == {"value": None, "threshold": 3.0}
    with pytest.raises(ValueError, match="not strict JSON: NaN"):  # what json.dumps alone writes
        strict_loads(json.dumps(record))


def test_write_json_writes_the_whole_record(tmp_path):
    path = write_json(tmp_path / "sub" / "report.json", {"a": [1.0, math.nan]})
    assert strict_loads(path.read_text()) == {"a": [1.0, None]}
    assert [p.name for p in path.parent.iterdir()] == ["report.json"]  # no temp file left
