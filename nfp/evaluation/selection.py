"""The shipping rule: is a candidate (a checkpoint, a refiner config) better than the
baseline on the validation sets? Better on most of the figures and none much worse; of
those that pass, the lowest mean ratio wins (MODEL_CARD.md, "Training history").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

FIGURES = ("N", "D", "R", "S", "render_rmse")  # what the rule weighs, per validation set
HANDHELD_CRITERION = 1.15  # issue 12: each hand-held figure within 15 % of its ideal one
MAX_WORSE = 0.03  # no figure more than 3 % worse than the baseline's



def ratio_cells(row: Mapping[str, float], ideal: Mapping[str, float] | None) -> list[str]:
    """Markdown cells of ``row``'s :data:`FIGURES`, each with its ratio to ``ideal`` in
    brackets (bold over :data:`HANDHELD_CRITERION`); ``None``: the figures alone."""
    cells = []
    for k in FIGURES:
        cell = f"{row[k]:.4f}"
        if ideal is not None:
            r = row[k] / ideal[k]
            cell += f" ({f'**{r:.3f}**' if r > HANDHELD_CRITERION else f'{r:.3f}'})"
        cells.append(cell)
    return cells


# validation set (an input kind, a file of scores) -> candidate -> figure -> mean value
Scores = Mapping[str, Mapping[str, Mapping[str, float]]]


@dataclass(frozen=True)
class Verdict:
    """One candidate against the baseline, over the sets where both were scored."""

    candidate: str
    better: int
    figures: int
    worst: float  # the largest candidate / baseline ratio
    mean: float  # the mean ratio
    passed: bool


def verdicts(scores: Scores, baseline: str, max_worse: float = MAX_WORSE,
             figures: Sequence[str] = FIGURES) -> list[Verdict]:
    """Each candidate of ``scores`` but ``baseline``: better on more than half of the
    figures, and no ratio above ``1 + max_worse``."""
    out = []
    for cand in dict.fromkeys(c for table in scores.values() for c in table):
        if cand == baseline:
            continue
        ratios = [table[cand][k] / table[baseline][k] for table in scores.values()
                  if cand in table and baseline in table for k in figures]
        if not ratios:
            continue
        better = sum(r < 1 for r in ratios)
        out.append(Verdict(cand, better, len(ratios), max(ratios), sum(ratios) / len(ratios),
                           2 * better > len(ratios) and max(ratios) <= 1 + max_worse))
    return out


def report(scores: Scores, baseline: str, max_worse: float = MAX_WORSE,
           figures: Sequence[str] = FIGURES) -> str:
    """The verdicts as lines of text, and the best candidate that passes."""
    lines = [f"shipping rule against {baseline}: better on most of {', '.join(figures)} "
             f"({', '.join(scores)}), none more than {max_worse:.0%} worse"]
    judged = verdicts(scores, baseline, max_worse, figures)
    lines += [f"  {'PASS' if v.passed else 'fail'}  better {v.better}/{v.figures}  worst "
              f"{v.worst - 1:+.1%}  mean {v.mean - 1:+.2%}  {v.candidate}" for v in judged]
    passing = [v for v in judged if v.passed]
    best = min(passing, key=lambda v: v.mean).candidate if passing else "none passes"
    lines.append(f"  best: {best}")
    return "\n".join(lines)
