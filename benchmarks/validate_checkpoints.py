"""Choose a model on validation: score bundles and training checkpoints on the validation set.

    python benchmarks/validate_checkpoints.py default RUN/checkpoints/step0001000.ckpt ... \
        [--count 24] [--inputs ideal handheld] [--symmetries 2] [--fill clipped] [--json OUT.json] \
        [--set data=deschaintre_split --set data.root=DIR --set 'data.val_sources=[...]']
    python benchmarks/validate_checkpoints.py --export RUN/checkpoints/step0001000.ckpt \
        --out BUNDLE [--json OUT.json] [--note "why this one"]
    python benchmarks/validate_checkpoints.py --blend default RUN/checkpoints/last.ckpt:live \
        --weight 0.5 --out BUNDLE [--note "why"]
    python benchmarks/validate_checkpoints.py --judge BASELINE.json CANDIDATES.json \
        [--baseline default] [--max-worse 0.03]
    python benchmarks/validate_checkpoints.py default RUN/checkpoints/last.ckpt --constancy

Candidates are bundle names or folders (``default``) and Lightning checkpoints of a
training run (``.ckpt``), scored with the weights their bundle would hold (the EMA average
where the run kept one; ``RUN/checkpoints/x.ckpt:live``: the live weights, which a short
extension's average still holds much of its start in), in the model its run's resolved
config builds (``RUN/config_resolved.yaml``: its relation and capture settings too).
The materials are the first ``--count`` of the validation set, ``data.val_sources``
(procedural seed 4243: never the test materials; ``--set`` overrides change that, as for
a run that validates on a folder's ``part: val`` files it does not fit), whole 256-px
samples through
``task=eval``'s loop and metrics, ideal and/or hand-held captures. Prints N, D, R, S and
re-rendering RMSE per candidate and input kind, the denoised captures' RMSE to the ideal
ones (``denoise_rmse``, as ``task=eval``), each candidate's ratio to the first one, and its
verdict under the shipping rule (MODEL_CARD.md): better than the first on most of the
figures, none more than ``--max-worse`` worse; the best that passes has the lowest mean
ratio. ``--judge A.json B.json [--baseline NAME]`` gives the verdicts of earlier runs'
scores (merged) without scoring again.

``--constancy`` also measures each candidate on issue 12's constancy criterion
(:func:`nfp.evaluation.clean_inputs.constancy`: constant materials whose near centre clips
must come back constant): its worst map deviation and where, printed with its verdict and
again by ``--judge``, and kept in ``--json`` (key ``constancy``) with every map's deviation
inside and outside each disc (``cells``); the shipping rule does not weigh it. With the
default ``--fill uniform`` every constant material comes back as the constant fitted to
its photos, whatever the network; ``--fill clipped`` measures the network's own maps (the
textured validation figures are the same with either: no such capture is taken as
uniform, ``benchmarks/uniform_gate.py``).

``--export`` writes the checkpoint's bundle (the run's resolved config, its training facts,
and the ``--json`` scores of that checkpoint as its validation metrics). ``--blend A B``
writes the weight interpolation ``(1 - w) A + w B`` of two candidates as a bundle
(:func:`nfp.learn.model.blend_models`), to be scored like any other.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from nfp.app.loading import load_model, subset_config
from nfp.app.runner import RESOLVED_CONFIG
from nfp.errors import InputError, exit_on_error
from nfp.evaluation.clean_inputs import CONSTANCY_RMSE, CONSTANTS, constancy
from nfp.evaluation.protocol import ModelMethod
from nfp.evaluation.selection import FIGURES, MAX_WORSE, report
from nfp.evaluation.testset import evaluate
from nfp.learn.fill import DEFAULT_FILL, FILLS
from nfp.learn.inference import DEFAULT_SYMMETRIES
from nfp.learn.model import MaterialModel, blend_models, build_model, save_bundle
from nfp.learn.training import checkpoint_weights

KEYS = ("N", "D", "R", "S", "render_rmse", "denoise_rmse")
INPUTS = ("ideal", "handheld")
CONSTANCY = "constancy"  # the --json key of --constancy's measurements


LIVE = ":live"  # a checkpoint's live weights rather than its average


def checkpoint_spec(spec: str) -> tuple[str, bool] | None:
    """``(path, average)`` of a checkpoint candidate, ``None`` for a bundle."""
    path = spec.removesuffix(LIVE)
    return (path, path == spec) if path.endswith(".ckpt") else None


def run_of(ckpt: str) -> Path:
    """The training run folder of ``RUN/checkpoints/x.ckpt``.

    Raises:
        InputError: naming the checkpoint, when it or its run's resolved config is missing.
    """
    if not Path(ckpt).is_file():
        raise InputError(ckpt, "does not exist")
    run = Path(ckpt).resolve().parent.parent
    if not (run / RESOLVED_CONFIG).is_file():
        raise InputError(ckpt, f"has no {RESOLVED_CONFIG} in {run} (is it in RUN/checkpoints/?)")
    return run


def checkpoint_model(path: str, average: bool) -> tuple[MaterialModel, Path]:
    """A training checkpoint's weights in its run's model, and the run folder."""
    run = run_of(path)
    model = build_model(OmegaConf.load(run / RESOLVED_CONFIG))
    return checkpoint_weights(path, model, average=average), run


def candidate(spec: str) -> MaterialModel:
    """A bundle by name or folder, or a training checkpoint in its run's model."""
    ckpt = checkpoint_spec(spec)
    return load_model(spec) if ckpt is None else checkpoint_model(*ckpt)[0]


def validation_config(count: int, inputs: str, overrides: list[str] | None = None
                      ) -> DictConfig:
    """``task=eval``'s config for the first ``count`` validation materials (``overrides``
    applied first: they may choose other validation sources, not the count or inputs)."""
    return subset_config("val", count, inputs, overrides)


def score(model: MaterialModel, count: int, inputs: str, symmetries: int,
          overrides: list[str] | None = None, fill: str = DEFAULT_FILL) -> dict[str, float]:
    """Mean figures of ``model`` on the first ``count`` validation materials: the loop and
    metrics of ``task=eval`` (:func:`nfp.evaluation.testset.evaluate`) on the val split
    (of :func:`validation_config`)."""
    cfg = validation_config(count, inputs, overrides)
    record, _ = evaluate(ModelMethod(model, symmetries, fill), "candidate", cfg, split="val")
    return {k: record["mean"][k] for k in KEYS}


def constancy_of(model: MaterialModel, symmetries: int, fill: str = DEFAULT_FILL
                ) -> dict[str, Any]:
    """Issue 12's constancy of ``model``: the largest of its maps' mean deviations (inside
    and outside the clipped disc of every constant material) and where it is; it passes
    below :data:`CONSTANCY_RMSE` (:func:`constancy_report`). A material whose near capture
    does not clip at the model's capture distances has no disc to measure: it is left out
    and named (``worst`` is ``None`` when no material clips). ``cells``: every deviation,
    keyed ``"d=.. r=.. s=..: MAP inside|outside"``."""
    cells, unclipped = {}, []
    for d, r, s in CONSTANTS:
        name = f"d={d} r={r} s={s}"
        try:
            got = constancy(model, d, r, s, symmetries=symmetries, fill=fill)
        except ValueError:  # its near capture does not saturate: no disc
            unclipped.append(name)
            continue
        for where, table in (("inside", got.inside), ("outside", got.outside)):
            cells.update({f"{name}: {m} {where}": value for m, value in table.items()})
    out: dict[str, Any] = {"worst": None, "where": "no constant material clips"}
    if cells:
        where = max(cells, key=cells.__getitem__)
        out = {"worst": cells[where], "where": where}
    out["cells"] = cells
    return {**out, "unclipped": unclipped} if unclipped else out


def materials_passed(cells: dict[str, float]) -> tuple[int, int]:
    """How many of the constant materials in :func:`constancy_of`'s ``cells`` pass (every
    map of theirs under :data:`CONSTANCY_RMSE`, inside and outside), and of how many."""
    worst: dict[str, float] = {}
    for key, value in cells.items():
        material = key.split(": ")[0]
        worst[material] = max(worst.get(material, 0.0), value)
    return sum(v < CONSTANCY_RMSE for v in worst.values()), len(worst)


def constancy_report(table: dict[str, dict[str, Any]]) -> str:
    """``--constancy``'s measurements as lines of text, one per candidate."""
    lines = [f"constancy (issue 12): every map within {CONSTANCY_RMSE} RMSE of its mean, "
             "inside and outside the clipped disc"]
    for spec, c in table.items():
        if c["worst"] is None:
            verdict, worst = "n/a ", "-"
        else:
            verdict = "PASS" if c["worst"] < CONSTANCY_RMSE else "fail"
            worst = f"{c['worst']:.4f}"
        count = ""
        if c.get("cells"):
            count = "{} of {} materials pass, ".format(*materials_passed(c["cells"]))
        skipped = f"; not clipped, left out: {', '.join(c['unclipped'])}" if c.get(
            "unclipped") else ""
        lines.append(f"  {verdict}  {count}worst {worst} ({c['where']}{skipped})  {spec}")
    return "\n".join(lines)


def export(ckpt: str, out: Path, scores: dict | None, note: str | None) -> None:
    spec = checkpoint_spec(ckpt)
    if spec is None:
        raise InputError(ckpt, "is not a training checkpoint (RUN/checkpoints/x.ckpt[:live])")
    path, average = spec
    model, run = checkpoint_model(path, average)
    summary = run / "train_summary.json"
    if not summary.is_file():  # it names the run's start weights and stage
        raise InputError(summary, "is missing: the run has not ended (export once it has; "
                         "a killed run: resume it to its end first)")
    facts = json.loads(summary.read_text())
    saved = torch.load(path, map_location="cpu", weights_only=True)
    steps = int(saved["global_step"])
    training = {"stage": facts["stage"], "steps": steps,
                "initialised_from": facts.get("initialised_from"),
                "checkpoint": Path(path).name + ("" if average else LIVE)}
    if "fit_seconds" in saved:  # fitting time to this checkpoint, over the run's resumes
        training["wall_time_s"] = round(float(saved["fit_seconds"]), 1)
    elif steps == int(facts["steps"]):  # older runs: the last checkpoint's is the run's
        training["wall_time_s"] = facts["wall_time_s"]
    if scores is not None:  # this script's validation, per input kind
        training["val_metrics"] = {inputs: table[ckpt] for inputs, table in scores.items()
                                   if inputs != CONSTANCY and ckpt in table}
    if note:
        training["selected"] = note
    save_bundle(model, out, {"training": training})
    print(f"bundle: {out}")


def merged_scores(files: list[Path]) -> tuple[dict[str, dict[str, dict[str, float]]],
                                              dict[str, dict[str, Any]]]:
    """The scores of several ``--json`` files, one table per input kind, and their
    ``--constancy`` measurements per candidate (later files win).

    Raises:
        InputError: naming a file that is not such a JSON.
    """
    merged: dict[str, dict[str, dict[str, float]]] = {}
    constant: dict[str, dict[str, Any]] = {}
    for path in files:
        try:
            data = json.loads(Path(path).read_text())
            if not isinstance(data, dict):
                raise ValueError("not a JSON object")
            found = data.pop(CONSTANCY, {})
            if not isinstance(found, dict) or not all(
                    isinstance(c, dict) and {"worst", "where"} <= set(c)
                    for c in found.values()):
                raise ValueError(f"{CONSTANCY!r} is not candidate -> worst, where")
            if not all(isinstance(t, dict) and all(set(FIGURES) <= set(r) for r in t.values())
                       for t in data.values()):
                raise ValueError("not input kind -> candidate -> figures")
        except (OSError, ValueError) as exc:
            raise InputError(path, f"is not a validate_checkpoints.py --json file ({exc})"
                             ) from None
        for inputs, table in data.items():
            merged.setdefault(inputs, {}).update(table)
        constant.update(found)
    return merged, constant


def blend(a: str, b: str, weight: float, out: Path, note: str | None) -> None:
    """Write ``(1 - weight) a + weight b`` as a bundle (the training facts name both)."""
    training: dict = {"stage": "blend", "blend": {"from": [a, b], "weight": weight}}
    if note:
        training["selected"] = note
    save_bundle(blend_models(candidate(a), candidate(b), weight), out, {"training": training})
    print(f"bundle: {out}")


def ratio(value: float, base: float) -> str:
    """``value / base`` to 3 decimals; ``n/a`` where the base is 0 (a model without a
    denoiser changes no capture: its denoise RMSE on ideal inputs is 0)."""
    return f"{value / base:.3f}" if base else "n/a"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("candidates", nargs="*", help="bundle names or folders, .ckpt files")
    ap.add_argument("--count", type=int, default=24, help="validation materials")
    ap.add_argument("--inputs", nargs="+", choices=INPUTS, default=["ideal", "handheld"])
    ap.add_argument("--symmetries", type=int, default=DEFAULT_SYMMETRIES,
                    help="infer.symmetries (default: the default of every entry point)")
    ap.add_argument("--fill", choices=FILLS, default=DEFAULT_FILL,
                    help="infer.fill (default: the default of every entry point)")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (1 on a shared machine: OpenMP threads spin)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override for the validation set (repeatable)")
    ap.add_argument("--json", help="write the scores here (after every candidate)")
    ap.add_argument("--constancy", action="store_true",
                    help="also measure issue 12's constancy criterion per candidate")
    ap.add_argument("--judge", nargs="+", type=Path, metavar="JSON",
                    help="--json files of earlier runs: print the verdicts of their scores")
    ap.add_argument("--baseline", help="--judge's baseline (default: its first candidate)")
    ap.add_argument("--max-worse", type=float, default=MAX_WORSE,
                    help="the shipping rule's tolerance per figure (default 0.03)")
    ap.add_argument("--export", help="a .ckpt to write as a bundle (with --out)")
    ap.add_argument("--blend", nargs=2, metavar=("A", "B"),
                    help="two candidates to write as the bundle (1 - w) A + w B (with --out)")
    ap.add_argument("--weight", type=float, default=0.5, help="--blend's w (default 0.5)")
    ap.add_argument("--out", type=Path, help="the bundle folder --export or --blend writes")
    ap.add_argument("--note", help="why this checkpoint (the bundle's training.selected)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if (args.export or args.blend) and args.out is None:
        ap.error("--export and --blend need --out")
    if args.blend:
        blend(*args.blend, args.weight, args.out, args.note)
        return
    if args.export:
        scores = json.loads(Path(args.json).read_text()) if args.json else None
        export(args.export, args.out, scores, args.note)
        return
    if args.judge:
        merged, constant = merged_scores(args.judge)
        scored = [c for table in merged.values() for c in table]
        baseline = args.baseline or next(iter(scored), None)
        if baseline not in scored:
            what = f"the baseline {baseline!r}" if baseline else "any candidate"
            raise InputError(args.judge[0], f"no scores of {what} in "
                             f"{len(args.judge)} --judge file(s)")
        print("\n" + report(merged, baseline, args.max_worse))
        if constant:
            print("\n" + constancy_report(constant))
        return
    if not args.candidates:
        ap.error("name at least one candidate")
    results: dict[str, dict[str, dict[str, float]]] = {k: {} for k in args.inputs}
    constant: dict[str, dict[str, Any]] = {}
    for spec in args.candidates:
        model = candidate(spec)
        for inputs in args.inputs:
            results[inputs][spec] = score(model, args.count, inputs, args.symmetries, args.set,
                                          args.fill)
            print(f"{inputs:8s} " + " ".join(f"{k}={results[inputs][spec][k]:.4f}"
                                             for k in KEYS) + f"  {spec}", flush=True)
        if args.constancy:
            constant[spec] = constancy_of(model, args.symmetries, args.fill)
            print(constancy_report({spec: constant[spec]}).splitlines()[1], flush=True)
        if args.json:
            Path(args.json).write_text(json.dumps(
                {**results, CONSTANCY: constant} if constant else results, indent=1))
    first = args.candidates[0]
    print(f"\nrelative to {first} ({' '.join(KEYS)}):")
    for inputs, table in results.items():
        for spec, row in table.items():
            rel = " ".join(ratio(row[k], table[first][k]) for k in KEYS)
            print(f"{inputs:8s} {rel}  {spec}")
    if len(args.candidates) > 1:
        print("\n" + report(results, first, args.max_worse))
    if constant:
        print("\n" + constancy_report(constant))


if __name__ == "__main__":
    exit_on_error("validate_checkpoints", main)
