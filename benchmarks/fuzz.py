"""Hostile-user fuzz: bad files, bad options, kills mid-run and API misuse (issue 15).

Each case runs ``python -m nfp ...`` in a subprocess (or an API call in this process) in
a temporary folder and is classified:

- ``clear error``: a non-zero exit whose last stderr line is ``nfp: error: ...`` (or
  Hydra's own one-line override error), no traceback; for the API, an ``NfpError`` whose
  message is one line;
- ``traceback``: any other failure;
- ``success``: exit 0 (and the case's own check of the outputs passed);
- ``silently wrong``: exit 0 where an error was due, or outputs that fail the check.

A case passes when its outcome is the expected one (and an error names what it must).
Prints a table and writes JSON (``--json``, default ``outputs/fuzz/fuzz.json``).

    python benchmarks/fuzz.py [--only SUBSTRING] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import OpenEXR
import torch

REPO = Path(__file__).resolve().parents[1]
CLEAR, TRACEBACK, SUCCESS, WRONG = "clear error", "traceback", "success", "silently wrong"
# A fast model for the many runs: the shipped stage-1 predictor (no denoiser).
MODEL = "checkpoint=predictor_only"
NO_EXPORT = "infer.exporters=[]"


@dataclass
class Case:
    """One hostile input.

    Attributes:
        name: short id; item: the issue-15 item it probes ("good": a behaviour to keep).
        expect: ``CLEAR`` or ``SUCCESS``.
        run: ``(work_dir) -> (outcome, detail)``.
        needle: text a clear error must contain.
    """

    name: str
    item: str
    expect: str
    run: Callable[[Path], tuple[str, str]]
    needle: str = ""


# ---- runners -------------------------------------------------------------------------
def nfp(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "nfp", *args], capture_output=True, text=True,
                          cwd=REPO, env=env, timeout=timeout)


def classify(res: subprocess.CompletedProcess) -> tuple[str, str]:
    lines = [ln for ln in res.stderr.strip().splitlines() if ln.strip()]
    last = lines[-1] if lines else ""
    if res.returncode == 0:
        said = [ln for ln in res.stdout.splitlines() if ln.startswith("nfp ")]
        return SUCCESS, said[0] if said else ""
    if "Traceback" in res.stderr:
        return TRACEBACK, last
    if last.startswith("nfp: error:"):
        return CLEAR, last
    hydra = [ln for ln in lines if "Could not override" in ln or "Key '" in ln
             or "Could not find" in ln or "Could not load" in ln]
    if hydra:  # Hydra's own override errors end with its HYDRA_FULL_ERROR hint
        return CLEAR, hydra[0]
    return TRACEBACK, last


def fill(args: tuple[str, ...] | list[str], work: Path) -> list[str]:
    """``{w}``: the case's work folder; ``{r}``: the shared inputs (two levels up)."""
    return [a.format(w=work, r=work.parents[1]) for a in args]


def cli(*args: str, check: Callable[[Path], str | None] | None = None,
        out: str = "out") -> Callable[[Path], tuple[str, str]]:
    """A case running ``python -m nfp ARGS hydra.run.dir=WORK/out``; ``{w}`` in an
    argument is the work folder. ``check(work)`` returns why a success is wrong."""
    def run(work: Path) -> tuple[str, str]:
        res = nfp(*fill(args, work), f"hydra.run.dir={work / out}")
        outcome, detail = classify(res)
        if outcome == SUCCESS and check is not None:
            why = check(work)
            if why:
                return WRONG, why
        return outcome, detail
    return run


def api(fn: Callable[[Path], Any], check: Callable[[Any], str | None] | None = None
        ) -> Callable[[Path], tuple[str, str]]:
    """A case calling ``fn(work)`` in this process."""
    from nfp.errors import NfpError

    def run(work: Path) -> tuple[str, str]:
        try:
            value = fn(work)
        except NfpError as e:
            msg = str(e)
            return (CLEAR if "\n" not in msg and msg.strip() else TRACEBACK), msg[:300]
        except Exception as e:  # a raw error is the finding
            first = str(e).splitlines()[0][:200] if str(e) else ""
            return TRACEBACK, f"{type(e).__name__}: {first}"
        why = check(value) if check is not None else None
        return (WRONG, why) if why else (SUCCESS, "")
    return run


def sequence(*steps: Callable[[Path], tuple[str, str]],
             check: Callable[[Path], str | None] | None = None
             ) -> Callable[[Path], tuple[str, str]]:
    """Steps in one work folder; the outcome is the last step's (earlier ones must
    succeed)."""
    def run(work: Path) -> tuple[str, str]:
        outcome, detail = SUCCESS, ""
        for i, step in enumerate(steps):
            outcome, detail = step(work)
            if i < len(steps) - 1 and outcome != SUCCESS:
                return TRACEBACK if outcome == TRACEBACK else WRONG, f"step {i + 1}: {detail}"
        if outcome == SUCCESS and check is not None and (why := check(work)):
            return WRONG, why
        return outcome, detail
    return run


# ---- inputs --------------------------------------------------------------------------
def save_rgb(path: Path, rgb: np.ndarray) -> Path:
    img = rgb if rgb.ndim == 2 else cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR if rgb.shape[2] == 3
                                                 else cv2.COLOR_RGBA2BGRA)
    cv2.imwrite(str(path), img)
    return path


def prepare(root: Path) -> None:
    """The shared inputs: a hand-held pair (JPEG + EXIF), an aligned rendered pair, a pair
    of another material, and batch folders."""
    from nfp import registry
    from nfp.io import write_exr, write_png
    from nfp.physics.render import capture_pair, to_ldr
    from nfp.plugins import discover
    from nfp.testing.simulate import handheld_photos

    discover()

    def material(seed: int, kind: str) -> Any:
        return registry.build("material", {"name": "procedural", "seed": seed,
                                           "kinds": [kind]})(0, 256)
    (root / "hh").mkdir()
    near, far = handheld_photos(material(5, "bricks"), 2.414, 10.0, seed=1).save(root / "hh")
    other = handheld_photos(material(9, "wood"), 2.414, 10.0, seed=2)
    save_rgb(root / "other_far.jpg", other.far)
    # Aligned rendered pairs: a smooth sample SIFT cannot register, a textured one it can.
    for folder, (seed, kind) in (("al", (3, "leather")), ("al_tex", (5, "bricks"))):
        (root / folder).mkdir()
        shots = capture_pair(material(seed, kind), 2.414, 10.0, 16.0)
        for name, shot in zip(("near", "far"), shots, strict=True):
            write_png(root / folder / f"{name}.png", to_ldr(shot[0], 2.2), bits=16)
        far_al = cv2.imread(str(root / folder / "far.png"), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(root / folder / "far_shifted.png"), np.roll(far_al, 6, axis=1))
    rgb = cv2.cvtColor(cv2.imread(str(near)), cv2.COLOR_BGR2RGB)
    save_rgb(root / "gray.png", cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
    save_rgb(root / "rgba.png", np.dstack([rgb, np.full(rgb.shape[:2], 200, np.uint8)]))
    save_rgb(root / "black.png", np.zeros((480, 640, 3), np.uint8))
    save_rgb(root / "white.png", np.full((256, 256, 3), 255, np.uint8))
    save_rgb(root / "tiny.png", np.full((16, 16, 3), 128, np.uint8))
    (root / "empty.jpg").write_bytes(b"")
    (root / "empty.tif").write_bytes(b"")
    (root / "cut.jpg").write_bytes(far.read_bytes()[:300])
    png = write_png(root / "whole.png", rgb.astype(np.float32) / 255, bits=8)
    (root / "cut.png").write_bytes(png.read_bytes()[: png.stat().st_size // 2])
    exr = write_exr(root / "whole.exr", rgb.astype(np.float32) / 255)
    (root / "cut.exr").write_bytes(exr.read_bytes()[: exr.stat().st_size // 2])
    nan = (rgb.astype(np.float32) / 255).copy()
    nan[5, 5] = np.nan
    # Written directly: nfp's own writer refuses NaN.
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {c: np.ascontiguousarray(nan[..., i]) for i, c in enumerate("RGB")}
                 ).write(str(root / "nan.exr"))
    for batch, names in (("pairs", ("a", "b", "c")), ("pairs_bad", ("good", "zero"))):
        for name in names:
            (root / batch / name).mkdir(parents=True)
            shutil.copy(near, root / batch / name / "near.jpg")
            shutil.copy(far, root / batch / name / "far.jpg")
    (root / "pairs_bad" / "zero" / "far.jpg").write_bytes(b"")


def pair_args(near: str = "{r}/hh/near.jpg", far: str = "{r}/hh/far.jpg") -> list[str]:
    return ["task=infer", f"input.near={near}", f"input.far={far}", MODEL, NO_EXPORT]


# ---- checks --------------------------------------------------------------------------
def report_of(work: Path, out: str = "out") -> dict[str, Any]:
    return json.loads((work / out / "report.json").read_text())


def method_is(method: str, negate: bool = False) -> Callable[[Path], str | None]:
    def check(work: Path) -> str | None:
        got = report_of(work)["registration"]["method"]
        bad = (got == method) if negate else (got != method)
        return f"registration method {got}" if bad else None
    return check


CORE = [f"{m}.{e}" for m in ("normal", "diffuse", "roughness", "specular") for e in ("png", "exr")]


def batch_whole(names: tuple[str, ...]) -> Callable[[Path], str | None]:
    def check(work: Path) -> str | None:
        out = work / "out"
        for n in names:
            missing = [f for f in (*CORE, "report.json") if not (out / n / f).is_file()]
            if missing:
                return f"{n} lacks {missing}"
        if list(out.glob(".staging-*")):
            return "staging folders left"
        return None
    return check


def leftovers(work: Path) -> tuple[str, str]:
    out = work / "out"
    (out / "a").mkdir(parents=True)
    (out / "a" / "report.json").write_text("{}")
    (out / "b").mkdir()
    (out / "b" / "diffuse.png").write_bytes(b"half")
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    (out / f".staging-{gone}@{socket.gethostname()}-x").mkdir()
    (out / ".staging-oldstyle").mkdir()
    return SUCCESS, ""


def kill_batch(work: Path) -> tuple[str, str]:
    """SIGKILL a batch run as soon as its first pair's result appears."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    args = ["task=infer", f"input.dir={work.parents[1]}/pairs", MODEL, NO_EXPORT,
            f"hydra.run.dir={work / 'out'}"]
    proc = subprocess.Popen([sys.executable, "-m", "nfp", *args], cwd=REPO, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while time.time() - t0 < 300 and proc.poll() is None:
        if (work / "out" / "a").exists():
            break
        time.sleep(0.05)
    time.sleep(1.0)  # somewhere inside the second pair
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    half = [d.name for d in (work / "out").iterdir()
            if d.is_dir() and not d.name.startswith(".")
            and not all((d / f).is_file() for f in (*CORE, "report.json"))]
    return (WRONG, f"half-written pairs {half}") if half else (SUCCESS, "")


def unchanged_config(work: Path) -> str | None:
    cfg = (work / "out" / "config_resolved.yaml").read_text()
    return None if "seed: 0" in cfg else "config_resolved.yaml rewritten"


# ---- API -----------------------------------------------------------------------------
_MODEL: list[Any] = []


def model() -> Any:
    if not _MODEL:
        import nfp

        _MODEL.append(nfp.load_model("predictor_only"))
    return _MODEL[0]


def captures(size: int = 32) -> tuple[torch.Tensor, torch.Tensor]:
    from nfp.physics.render import capture_pair
    from nfp.physics.svbrdf import SVBRDF

    return capture_pair(SVBRDF.constant(d=0.4, r=0.4, s=0.05, size=size), 2.414, 10.0, 16.0)


def predict(transform: Callable[[torch.Tensor, torch.Tensor], tuple[Any, Any]]
            ) -> Callable[[Path], Any]:
    return lambda work: model().predict(*transform(*captures()))


def estimate(transform: Callable[[torch.Tensor, torch.Tensor], tuple[Any, Any]]
             ) -> Callable[[Path], Any]:
    from nfp.learn.inference import estimate as est

    return lambda work: est(model(), *transform(*captures()), 2.414, 10.0)


def with_inf(n: torch.Tensor, f: torch.Tensor) -> tuple[Any, Any]:
    n = n.clone()
    n[0, 0, 1, 1] = math.inf
    return n, f


def write_bytes(name: str, data: bytes) -> Callable[[Path], Path]:
    def make(work: Path) -> Path:
        (work / name).write_bytes(data)
        return work / name
    return make


def load_weights(data: bytes) -> Callable[[Path], Any]:
    import nfp

    return lambda work: nfp.load_model("nfplight_reference",
                                       weights=write_bytes("net_g.pth", data)(work))


def load_unrecognised_pth(work: Path) -> Any:
    import nfp

    torch.save({"w": torch.zeros(1)}, work / "x.pth")
    return nfp.load_model(str(work / "x.pth"))


def is_float32(svbrdf: Any) -> str | None:
    d = getattr(svbrdf, "svbrdf", svbrdf).d
    return None if d.dtype == torch.float32 and torch.isfinite(d).all() else f"maps {d.dtype}"


# ---- the table -----------------------------------------------------------------------
def cases() -> list[Case]:
    H = "{r}/hh"
    A = "{r}/al"
    cuda = torch.cuda.is_available()
    return [
        # behaviours to keep
        Case("good_pair_exif", "good", SUCCESS, cli(*pair_args())),
        Case("truncated_png", "good", CLEAR, cli(*pair_args(near="{r}/cut.png")), "cut.png"),
        Case("truncated_jpeg", "good", CLEAR, cli(*pair_args(far="{r}/cut.jpg")), "cut.jpg"),
        Case("nan_exr", "good", CLEAR, cli(*pair_args(near="{r}/nan.exr")), "NaN"),
        Case("black_far", "good", CLEAR, cli(*pair_args(far="{r}/black.png")), "black"),
        Case("white_near", "good", CLEAR, cli(*pair_args(near="{r}/white.png")),
             "over-exposed"),
        Case("unrelated_pair", "good", CLEAR, cli(*pair_args(far="{r}/other_far.jpg")),
             "other_far.jpg"),
        Case("gray_near", "good", SUCCESS, cli(*pair_args(near="{r}/gray.png"))),
        Case("rgba_near", "good", SUCCESS, cli(*pair_args(near="{r}/rgba.png"))),
        Case("unknown_plugin", "good", CLEAR, cli(*pair_args(), "registration=nope"), "nope"),
        Case("unknown_key", "good", CLEAR, cli("capture.nearr=3"), "nearr"),
        Case("unknown_plugin_param", "good", CLEAR, cli("task=render", "+relation.kll=1"),
             "kll"),
        # 2, 6: batches appear whole; leftovers and stale staging are not trusted
        Case("batch_leftovers", "2,6", SUCCESS, sequence(
            leftovers, cli("task=infer", "input.dir={r}/pairs", MODEL, NO_EXPORT),
            check=batch_whole(("a", "b", "c")))),
        Case("batch_sigkill_then_rerun", "2,6", SUCCESS, sequence(
            kill_batch, cli("task=infer", "input.dir={r}/pairs", MODEL, NO_EXPORT),
            check=batch_whole(("a", "b", "c")))),
        # 5: a refused re-run changes nothing and loads no model
        Case("rerun_refused", "5", CLEAR, sequence(
            cli(*pair_args()),
            cli(*pair_args(), "seed=7", "checkpoint=/no/such/bundle")),
             "already exists from an earlier run"),
        Case("rerun_keeps_config", "5", SUCCESS, sequence(
            cli(*pair_args()),
            lambda w: (SUCCESS, "") if classify(nfp(*fill(pair_args(), w),
                                                     "seed=7", f"hydra.run.dir={w / 'out'}")
                                                 )[0] == CLEAR else (WRONG, "not refused"),
            check=unchanged_config)),
        # 8: capture distances
        Case("render_near_0", "8", CLEAR, cli("task=render", "capture.near=0"), "capture.near=0"),
        Case("infer_near_neg", "8", CLEAR, cli(*pair_args(), "capture.near=-1"),
             "capture.near=-1"),
        Case("train_far_lt_near", "8", CLEAR,
             cli("task=train", "capture.near=12", "capture.far=4", "trainer.max_steps=1"),
             "0 < capture.near < capture.far"),
        # 9, 16: the API
        Case("predict_uint8", "9", CLEAR, api(predict(lambda n, f: ((n * 255).byte(), f))),
             "uint8"),
        Case("predict_int", "9", CLEAR, api(predict(lambda n, f: ((n * 255).long(), f))),
             "int64"),
        Case("predict_bool", "9", CLEAR, api(predict(lambda n, f: (n > 0.1, f))), "bool"),
        Case("predict_inf", "9", CLEAR, api(predict(with_inf)), "NaN/inf"),
        Case("predict_nan", "9", CLEAR, api(predict(lambda n, f: (n, f * math.nan))),
             "NaN/inf"),
        Case("predict_size_mismatch", "16", CLEAR,
             api(predict(lambda n, f: (n, f[..., :16, :16]))), "differ in shape"),
        Case("predict_batch_mismatch", "16", CLEAR,
             api(predict(lambda n, f: (n.expand(2, -1, -1, -1), f))), "differ in shape"),
        Case("predict_empty_batch", "16", CLEAR, api(predict(lambda n, f: (n[:0], f[:0]))),
             "empty"),
        Case("predict_float64", "16", SUCCESS,
             api(predict(lambda n, f: (n.double(), f.double())), is_float32)),
        Case("predict_float16", "16", SUCCESS,
             api(predict(lambda n, f: (n.half(), f.half())), is_float32)),
        Case("predict_numpy", "16", CLEAR, api(predict(lambda n, f: (n.numpy(), f.numpy()))),
             "torch.Tensor"),
        Case("predict_list", "16", CLEAR, api(predict(lambda n, f: (n.tolist(), f))),
             "torch.Tensor"),
        Case("estimate_uint8", "16", CLEAR, api(estimate(lambda n, f: ((n * 255).byte(), f))),
             "uint8"),
        Case("estimate_size_mismatch", "16", CLEAR,
             api(estimate(lambda n, f: (n, f[..., :16, :16]))), "differ in shape"),
        Case("estimate_float64", "16", SUCCESS,
             api(estimate(lambda n, f: (n.double(), f.double())), is_float32)),
        Case("load_model_cuda", "16", SUCCESS if cuda else CLEAR,
             api(lambda w: __import__("nfp").load_model("predictor_only", device="cuda")),
             "" if cuda else "CUDA"),
        # 10: swapped or identical pairs
        Case("swapped_pair", "10", CLEAR,
             cli(*pair_args(near=f"{A}/far.png", far=f"{A}/near.png"), "registration=none"),
             "swapped"),
        Case("swapped_handheld", "10", CLEAR,
             cli(*pair_args(near=f"{H}/far.jpg", far=f"{H}/near.jpg"))),
        Case("same_file_twice", "10", CLEAR, cli(*pair_args(near=f"{H}/near.jpg",
                                                            far=f"{H}/near.jpg")), "same image"),
        Case("swapped_override", "10", SUCCESS,
             cli(*pair_args(near=f"{A}/far.png", far=f"{A}/near.png"), "registration=none",
                 "quality.swap_error=null")),
        # 11, 12: damaged files
        Case("empty_jpg", "11", CLEAR, cli(*pair_args(far="{r}/empty.jpg")), "0 bytes"),
        Case("empty_tif", "11", CLEAR, cli(*pair_args(near="{r}/empty.tif")), "0 bytes"),
        Case("empty_jpg_in_batch", "11", CLEAR,
             cli("task=infer", "input.dir={r}/pairs_bad", MODEL, NO_EXPORT),
             "far.jpg: is empty (0 bytes)"),
        Case("truncated_exr", "12", CLEAR, cli(*pair_args(near="{r}/cut.exr")), "cut.exr"),
        # 13, 14: options
        Case("input_dir_missing", "13", CLEAR,
             cli("task=infer", "input.dir={r}/nope", MODEL), "input.dir not found"),
        Case("input_dir_is_file", "13", CLEAR,
             cli("task=infer", f"input.dir={H}/near.jpg", MODEL), "input.dir is a file"),
        Case("resolution_abc", "14", CLEAR, cli(*pair_args(), "infer.resolution=abc"),
             "infer.resolution=abc"),
        Case("resolution_0", "14", CLEAR, cli(*pair_args(), "infer.resolution=0"),
             "infer.resolution=0"),
        # 15: weights files
        Case("load_model_pth_file", "15", CLEAR, api(load_unrecognised_pth),
             "no predictor recognises"),
        Case("weights_random_bytes", "15", CLEAR, api(load_weights(os.urandom(4096))),
             "not a loadable torch checkpoint"),
        Case("weights_empty", "15", CLEAR, api(load_weights(b"")), "empty (0 bytes)"),
        # 17: tiny photo
        Case("tiny_photo", "17", CLEAR, cli(*pair_args(near="{r}/tiny.png")), "16x16 px"),
        # pre-aligned pairs
        Case("aligned_auto", "aligned", SUCCESS,
             cli(*pair_args(near=f"{A}/near.png", far=f"{A}/far.png"), "registration=auto",
                 check=method_is("none"))),
        Case("aligned_none", "aligned", SUCCESS,
             cli(*pair_args(near=f"{A}/near.png", far=f"{A}/far.png"), "registration=none",
                 check=method_is("none"))),
        Case("aligned_textured_auto", "aligned", SUCCESS,
             cli(*pair_args(near=f"{A}_tex/near.png", far=f"{A}_tex/far.png"),
                 "registration=auto", check=method_is("none"))),
        Case("shifted_textured_auto", "aligned", SUCCESS,
             cli(*pair_args(near=f"{A}_tex/near.png", far=f"{A}_tex/far_shifted.png"),
                 "registration=auto", check=method_is("sift"))),
        Case("shifted_smooth_auto", "aligned", CLEAR,
             cli(*pair_args(near=f"{A}/near.png", far=f"{A}/far_shifted.png"),
                 "registration=auto"), "none: the pair is not aligned as given"),
        Case("none_needs_same_size", "aligned", CLEAR, cli(*pair_args(), "registration=none"),
             "differ in size"),
    ]


def verdict(case: Case, outcome: str, detail: str, work: Path) -> bool:
    if outcome != case.expect:
        return False
    return outcome != CLEAR or fill([case.needle], work)[0] in detail or not case.needle


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="",
                        help="comma-separated: run the cases whose name has one of these")
    parser.add_argument("--json", type=Path, default=REPO / "outputs" / "fuzz" / "fuzz.json")
    args = parser.parse_args()
    selected = [c for c in cases() if any(part in c.name for part in args.only.split(","))]
    if not selected:
        parser.error(f"--only {args.only!r} matches no case; the cases: "
                     + ", ".join(c.name for c in cases()))
    root = Path(tempfile.mkdtemp(prefix="nfp-fuzz-"))
    try:
        rows = run_cases(selected, root)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    width = max(len(r["case"]) for r in rows)
    print(f"\n{'case':{width}s}  item     expected        outcome         pass")
    for r in rows:
        print(f"{r['case']:{width}s}  {r['item']:7s}  {r['expected']:14s}  {r['outcome']:14s}  "
              f"{'yes' if r['pass'] else 'NO'}")
    counts = {k: sum(r["outcome"] == k for r in rows) for k in (CLEAR, TRACEBACK, SUCCESS, WRONG)}
    print(f"\n{sum(r['pass'] for r in rows)}/{len(rows)} as expected; " +
          ", ".join(f"{v} {k}" for k, v in counts.items()))
    from nfp.io import atomic_write  # nfp is imported where used, as in the cases

    with atomic_write(args.json) as tmp:
        tmp.write_text(json.dumps({"cases": rows, "counts": counts}, indent=2))
    print(f"JSON: {args.json}")


def run_cases(selected: list[Case], root: Path) -> list[dict[str, Any]]:
    """Run ``selected`` in folders under ``root`` (prepared first): one row per case."""
    prepare(root)
    rows = []
    for case in selected:
        work = root / "runs" / case.name
        work.mkdir(parents=True)
        t0 = time.perf_counter()
        outcome, detail = case.run(work)
        ok = verdict(case, outcome, detail, work)
        detail = detail.replace(str(root), "<tmp>")
        rows.append({"case": case.name, "item": case.item, "expected": case.expect,
                     "outcome": outcome, "pass": ok, "seconds": round(time.perf_counter() - t0, 1),
                     "detail": detail})
        print(f"{'ok ' if ok else 'BAD'} {case.name:28s} {outcome:15s} {detail[:110]}",
              file=sys.stderr, flush=True)
    return rows


if __name__ == "__main__":
    main()
