"""The shipping rule (nfp.evaluation.selection) and the refiner tuning script's reader."""

from __future__ import annotations

import json

import pytest

from nfp.errors import InputError
from nfp.evaluation.selection import FIGURES, report, verdicts
from tests.benchmark_scripts import load_script

BASE = dict.fromkeys(FIGURES, 0.1)


def scaled(*factors: float) -> dict[str, float]:
    """Figures of a candidate: ``factors`` times the baseline's (N D R S render)."""
    return {k: 0.1 * f for k, f in zip(FIGURES, factors, strict=True)}


SCORES = {"ideal": {"base": BASE, "good": scaled(.9, .9, .9, 1.02, .99),
                    "one_bad": scaled(.9, .9, .9, .9, 1.05)},
          "handheld": {"base": BASE, "good": scaled(.95, 1.01, .99, 1.0, 1.0),
                       "one_bad": scaled(.9, .9, .9, .9, .9)}}


def test_a_candidate_passes_when_most_figures_are_better_and_none_much_worse():
    v = {x.candidate: x for x in verdicts(SCORES, "base")}
    assert set(v) == {"good", "one_bad"}
    good = v["good"]
    assert good.passed and good.better == 6 and good.figures == 10  # 4 ideal + 2 hand-held
    assert good.worst == pytest.approx(1.02)
    assert good.mean == pytest.approx(sum([.9, .9, .9, 1.02, .99, .95, 1.01, .99, 1, 1]) / 10)
    assert not v["one_bad"].passed and v["one_bad"].better == 9  # one figure 5 % worse
    assert verdicts(SCORES, "base", max_worse=0.06)[1].passed


def test_half_the_figures_better_is_not_most_and_unscored_sets_are_skipped():
    even = {"ideal": {"base": BASE, "half": scaled(.9, .9, 1.0, 1.0, 1.01)},
            "handheld": {"base": BASE}}
    (half,) = verdicts(even, "base")
    assert half.figures == 5 and half.better == 2 and not half.passed
    assert verdicts({"ideal": {"base": BASE}, "handheld": {"other": BASE}}, "base") == []


def test_the_report_names_the_best_that_passes():
    text = report(SCORES, "base")
    assert "PASS  better 6/10  worst +2.0%" in text and "fail  better 9/10" in text
    assert text.endswith("best: good")
    assert report({"ideal": {"base": BASE, "x": scaled(1.1, 1, 1, 1, 1)}}, "base").endswith(
        "best: none passes")


def test_refine_tuning_reads_and_averages_its_json_files_and_names_a_bad_one(tmp_path):
    script = load_script("refine_tuning")
    rows = {"materials": ["a", "b"], "none": [BASE, BASE],
            '{"name": "maps"}': [scaled(.8, .9, .9, .9, .9), scaled(1.0, .9, .9, .9, .9)]}
    (tmp_path / "set.json").write_text(json.dumps(rows))
    scores = script.read_scores(tmp_path / "set.json")
    assert list(scores) == ["none", '{"name": "maps"}']
    assert script.means(scores)['{"name": "maps"}']["N"] == pytest.approx(0.09)
    (tmp_path / "bad.json").write_text(json.dumps({"none": [BASE]}))
    with pytest.raises(InputError, match=r"bad\.json: .*no 'materials' list"):
        script.read_scores(tmp_path / "bad.json")
