"""``task=infer``: two photos (or a folder of pairs) -> production-ready maps.

Per pair: load (EXIF orientation, linear decode) -> quality checks -> register the far
photo onto the near one -> cut and resample the material square -> denoise, relation
map, predict (tiled above ``infer.tile`` px) -> maps (PNG 16-bit and EXR), a DirectX
normal map, ``preview.png``, ``report.json`` and the ``infer.exporters`` (glTF, viewer).
A batch (``input.dir``) skips pairs already done and records failures in
``summary.json`` without stopping the others.
"""

from __future__ import annotations

import json
import logging
import platform
import time
import traceback
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig
from tqdm import tqdm

from nfp import __version__, registry
from nfp.app.loading import load_checkpoint
from nfp.capture import quality as qc
from nfp.capture.heights import SHOT_HEIGHT_MODES, ShotHeights, capture_heights
from nfp.capture.pairs import NATIVE_MAX, AlignedPair, align, measured_kl, overlay, photo_checks
from nfp.capture.quality import quality_config
from nfp.errors import ConfigError, InputError, NfpError, check_choice
from nfp.io import IMAGE_EXTENSIONS, save_maps_folder, write_png
from nfp.io.export import run_exporters
from nfp.io.outputs import StagedOutputs, refuse_existing
from nfp.io.photos import Photo, exposure_ratio, load_photo
from nfp.io.records import write_json
from nfp.io.viz import contact_sheet, robust_normalize
from nfp.learn import refinement
from nfp.learn.detail import DETAILS
from nfp.learn.fill import FILLS
from nfp.learn.inference import Estimate, estimate
from nfp.learn.model import MaterialModel, checkpoint_path
from nfp.physics.metrics import RenderConfigs, rerender
from nfp.physics.render import to_ldr
from nfp.physics.svbrdf import SVBRDF
from nfp.registry import register

log = logging.getLogger("nfp.infer")
REPORT = "report.json"
# What every finished pair holds besides report.json and its report's "exported" files.
CORE_OUTPUTS = (*(f"{m}.{ext}" for m in ("normal", "diffuse", "roughness", "specular")
                  for ext in ("png", "exr")), "normal_directx.png", "preview.png", "overlay.png")
# Below this working resolution the networks' downsampling leaves nothing to see.
MIN_RESOLUTION = 32
# Preview lights: raking from three sides, so relief and gloss both show.
RELIGHT = torch.tensor([[1.6, 1.2, 1.8], [-1.8, 0.4, 1.6], [0.2, -1.4, 2.2]])


def declared_mismatch(model: MaterialModel, cfg: DictConfig) -> str | None:
    """What is wrong with the declared capture distances for this model, or ``None``."""
    trained = {k: float(model.capture[k]) for k in ("near", "far")}
    given = {k: float(cfg.capture[k]) for k in ("near", "far")}
    if all(abs(trained[k] - given[k]) < 1e-6 for k in trained):
        return None
    return (f"the model was trained for h_N={trained['near']:g}, h_F={trained['far']:g} but "
            f"the photos are declared at h_N={given['near']:g}, h_F={given['far']:g} "
            "(capture.near / capture.far); expect worse maps, or retrain for these distances")


def check_distances(model: MaterialModel, cfg: DictConfig) -> list[str]:
    """Warnings when the photos' declared capture distances differ from the model's
    training. ``infer.strict`` makes that an error here, except with ``infer.heights=auto``:
    there only a pair that falls back to the declared distances is refused
    (:func:`infer_pair`)."""
    msg = declared_mismatch(model, cfg)
    if msg is None or str(cfg.infer.heights) == "measured":
        return []  # measured: the declared distances are not used (shot_heights checks)
    if str(cfg.infer.heights) == "auto":
        msg += (" (with infer.heights=auto they apply only to pairs whose photos do not "
                "give the heights: the shot_heights check compares the measured ones)")
    elif cfg.infer.strict:
        raise ConfigError(msg + " [infer.strict=true]")
    log.warning(msg)
    return [msg]


def preview(pair: AlignedPair, est: Estimate, gamma: float, size: int = 256) -> Any:
    """Inputs, maps and re-renderings under three new lights, as one labelled sheet."""
    m = est.svbrdf.resize(size) if est.svbrdf.resolution[0] > size else est.svbrdf
    camera = torch.tensor([[0.0, 0.0, 2.414]]).expand(len(RELIGHT), 3)
    renders = rerender(m, RenderConfigs(RELIGHT, camera))
    rel = est.relation
    return contact_sheet([
        [("near", to_ldr(pair.near, gamma)), ("far (registered)", to_ldr(pair.far, gamma)),
         ("relation (log)", robust_normalize(rel.relation_log)), ("over-exposed", rel.mask)],
        [("normal", (m.n + 1) / 2), ("diffuse", m.d), ("roughness", m.r), ("specular", m.s)],
        [(f"relit {i + 1}", renders[i]) for i in range(len(RELIGHT))],
    ])


def write_outputs(out: StagedOutputs, svbrdf: SVBRDF, pair: AlignedPair, est: Estimate,
                  cfg: DictConfig, report: dict[str, Any]) -> None:
    """Maps, previews and exporters into the staging folder (``report`` gets the list of
    exported files; the caller writes it last, with the timings)."""
    svbrdf = svbrdf.to("cpu")
    save_maps_folder(svbrdf, out.staging, formats=("png", "exr"))
    dx = (svbrdf.n + 1) / 2 * torch.tensor([1.0, -1.0, 1.0]).view(1, 3, 1, 1) \
        + torch.tensor([0.0, 1.0, 0.0]).view(1, 3, 1, 1)  # DirectX: green = 1 - green
    write_png(out.path("normal_directx.png"), dx[0], bits=16)
    write_png(out.path("preview.png"), preview(pair, est, float(cfg.capture.gamma)), bits=8)
    write_png(out.path("overlay.png"), overlay(pair.near[0].permute(1, 2, 0).numpy(),
                                               pair.far[0].permute(1, 2, 0).numpy()), bits=8)
    written = run_exporters(cfg, svbrdf, out.staging, out.out_dir.name)
    report["exported"] = [str(p.relative_to(out.staging)) for p in written]


def working_resolution(cfg: DictConfig) -> int | None:
    """``infer.resolution`` as a pixel count (``None`` for ``native``: the material
    square's own side), or a ConfigError saying what it must be."""
    value = cfg.infer.resolution
    if str(value).strip() == "native":
        return None
    try:
        res = int(value) if not isinstance(value, bool) else -1
    except (TypeError, ValueError):
        res = -1
    if res < MIN_RESOLUTION or str(res) != str(value).strip():
        raise ConfigError(f"infer.resolution={value}: expected a whole number of pixels "
                          f">= {MIN_RESOLUTION} (e.g. 256, 1024) or native (the photo's "
                          f"material square, at most {NATIVE_MAX} px)")
    return res


def pair_heights(cfg: DictConfig, near: Photo, far: Photo, pair: AlignedPair, ratio: float,
                 kl: float, q: qc.QualityConfig) -> ShotHeights:
    """The heights ``infer.heights`` gives a registered pair (:func:`capture_heights`),
    cross-checked by its centre ratio ``kl`` (:func:`measured_kl` with K_theta 1)."""
    return capture_heights(str(cfg.infer.heights), near, far, pair.registration.H,
                           pair.square, (float(cfg.capture.near), float(cfg.capture.far)),
                           kl, ratio, q.kl_tolerance)


def infer_pair(near_path: Path, far_path: Path, out_dir: Path, model: MaterialModel,
               registrar: Any, cfg: DictConfig, notes: list[str],
               whole: bool = False) -> dict[str, Any]:
    """One pair end to end; outputs appear in ``out_dir`` only when all succeeded
    (``whole``: ``out_dir`` is the pair's own folder and appears in one rename)."""
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    gamma, q = float(cfg.capture.gamma), quality_config(cfg)
    near, far = load_photo(near_path, gamma), load_photo(far_path, gamma)
    timings["load_s"] = time.perf_counter() - t0
    checks = photo_checks(near, far, q)
    qc.raise_on_errors(checks, f"{near_path} / {far_path}")
    t = time.perf_counter()
    pair = align(near, far, registrar, working_resolution(cfg), q)
    resolution = int(pair.near.shape[-1])
    timings["register_s"] = time.perf_counter() - t
    ratio, ratio_source = exposure_ratio(near, far, float(cfg.capture.exposure_ratio))
    # K_L once, over the centre, where K_theta is 1 at any heights (measured_kl): the
    # heights' cross-check and the K_L quality check
    kl = measured_kl(pair.near, pair.far, clip_level=q.clip_level)
    heights = pair_heights(cfg, near, far, pair, ratio, kl, q)
    h_n, h_f = heights.near, heights.far
    shot = qc.shot_heights(None if heights.measured is None else (h_n, h_f),
                           (float(model.capture["near"]), float(model.capture["far"])), q)
    if cfg.infer.strict:
        wrong = shot.message if shot.level != "ok" else (
            None if heights.measured is not None else declared_mismatch(model, cfg))
        if wrong:  # auto's fallback to off-model declared distances is refused here
            raise InputError(near_path, f"{wrong} [infer.strict=true]")
    order = qc.near_far_order(pair.near[0].permute(1, 2, 0).numpy(),
                              pair.far[0].permute(1, 2, 0).numpy(), h_n, h_f, q)
    qc.raise_on_errors([order], f"{near_path} / {far_path}")
    device = next(model.parameters(), torch.empty(0)).device
    t = time.perf_counter()
    est = estimate(model, pair.near.to(device), pair.far.to(device), h_n, h_f, ratio,
                   int(cfg.infer.tile), int(cfg.infer.overlap), int(cfg.infer.symmetries),
                   str(cfg.infer.fill), str(cfg.infer.detail))
    timings["estimate_s"] = time.perf_counter() - t
    t = time.perf_counter()
    # No valid mask: the material square lies wholly inside the registered far photo.
    est, refined = refinement.refined_estimate(refinement.build(cfg.refiner), model,
                                               pair.near.to(device), pair.far.to(device),
                                               replace(refinement.CaptureFacts.from_config(
                                                   cfg, ratio), h_near=h_n, h_far=h_f), est)
    timings["refine_s"] = time.perf_counter() - t
    expected = (h_f / h_n) ** 2 * ratio
    checks += [*pair.checks, order, qc.kl_consistency(kl, expected, q), shot]
    report = {
        "inputs": {"near": _photo_facts(near), "far": _photo_facts(far)},
        **pair.report(),
        "capture": {"near": h_n, "far": h_f, "heights": heights.to_json(), "exposure_ratio": ratio,
                    "exposure_ratio_source": ratio_source, "resolution": resolution},
        "quality": {"summary": qc.summary(checks), "checks": [c.to_json() for c in checks]},
        # the far photo's scale on its way to the network (exposure ratio, far height)
        "far_gain": est.far_gain,
        "k_l_used": float(est.relation.k_l[0]),
        "h_near_used": float(est.relation.h_near[0]),  # relation.heights=kl: the K_L height
        # above the model's training resolution: where the maps' detail came from
        "detail": {"mode": str(cfg.infer.detail), "trained_resolution": model.resolution,
                   "used": resolution > model.resolution},
        # the shares of the sample whose maps infer.fill=clipped filled (both photos clip)
        # and whose diffuse colour it took from around (the near one clips)
        "fill": {"mode": str(cfg.infer.fill),
                 **{f"{k}_fraction": 0.0 if v is None else float(v.float().mean())
                    for k, v in (("filled", est.filled), ("recoloured", est.recoloured))},
                 # infer.fill=uniform: the constant fitted to the photos (used: its maps
                 # are the output), or None where no fit ran (the photos are not radially
                 # uniform, or too small)
                 "uniform": None if not est.uniform or est.uniform[0] is None
                 else est.uniform[0].to_json()},
        "refine": refined,
        "notes": notes,
        "model": {"checkpoint": str(checkpoint_path(cfg.checkpoint)),
                  "trained_capture": model.capture},
        "versions": {"nfp": __version__, "torch": torch.__version__,
                     "python": platform.python_version()},
    }
    t = time.perf_counter()
    with StagedOutputs(out_dir, whole=whole, last=(REPORT,)) as out:
        write_outputs(out, est.svbrdf, pair, est, cfg, report)
        report["timings"] = {**timings, "write_s": time.perf_counter() - t,
                             "total_s": time.perf_counter() - t0}
        write_json(out.path(REPORT), report)
    for c in checks:
        if c.level == "warn":
            log.warning("%s: %s", near_path.parent.name or near_path.name, c.message)
    return report


def _photo_facts(p: Photo) -> dict[str, Any]:
    return {"path": str(p.path), "size": list(p.size), "exif": p.exif, "notes": p.notes}


def find_pair(folder: Path) -> tuple[Path, Path]:
    """The ``near.*`` and ``far.*`` photos of a batch item folder."""
    found = {}
    for role in ("near", "far"):
        hits = sorted(p for p in folder.iterdir()
                      if p.stem.lower() == role and p.suffix.lower() in IMAGE_EXTENSIONS)
        if len(hits) != 1:
            raise InputError(folder, f"needs exactly one {role}.<ext> photo "
                             f"({', '.join(IMAGE_EXTENSIONS)}), found {len(hits)}")
        found[role] = hits[0]
    return found["near"], found["far"]


def finished(folder: Path) -> bool:
    """``folder`` holds a whole pair result: a readable report.json and every file it
    implies (:data:`CORE_OUTPUTS` and its ``exported`` list)."""
    try:
        report = json.loads((folder / REPORT).read_text())
    except (OSError, ValueError):
        return False
    exported = report.get("exported", []) if isinstance(report, dict) else []
    return all((folder / f).is_file() for f in (*CORE_OUTPUTS, *exported))


def set_aside(folder: Path) -> Path:
    """Rename an unfinished pair folder (left by a killed run of an older nfp) to a free
    ``NAME.incomplete[-k]`` beside it, so the pair is redone and nothing is deleted."""
    dest, k = folder.with_name(f"{folder.name}.incomplete"), 1
    while dest.exists():
        k += 1
        dest = folder.with_name(f"{folder.name}.incomplete-{k}")
    folder.rename(dest)
    return dest


def infer_batch(root: Path, out_dir: Path, model: MaterialModel, registrar: Any,
                cfg: DictConfig, notes: list[str]) -> dict[str, Any]:
    """Every pair folder of ``root`` into ``out_dir/<name>/``, each appearing whole (staged
    beside it, then renamed): a finished one is skipped, an unfinished leftover set aside."""
    items = sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))
    if not items:
        raise InputError(root, "holds no sub-folders (one per near/far pair)")
    summary: dict[str, Any] = {"done": [], "skipped": [], "failed": {}}
    for item in tqdm(items, desc="infer", unit="pair"):
        dest = out_dir / item.name
        if finished(dest):
            summary["skipped"].append(item.name)
            continue
        if dest.exists():
            log.warning("%s: unfinished result of an earlier run set aside as %s", item.name,
                        set_aside(dest).name)
        try:
            near, far = find_pair(item)
            infer_pair(near, far, dest, model, registrar, cfg, notes, whole=True)
            summary["done"].append(item.name)
        except NfpError as e:
            summary["failed"][item.name] = str(e)
            log.error("%s failed: %s", item.name, e)
        except Exception as e:  # a bug must not lose the other pairs either
            summary["failed"][item.name] = f"internal error: {e!r}"
            log.error("%s failed with an internal error:\n%s", item.name, traceback.format_exc())
    write_json(out_dir / "summary.json", summary)
    return summary


def single_pair(cfg: DictConfig) -> bool:
    """Whether ``cfg`` names one pair (else a batch folder); a ConfigError when neither
    or both are given."""
    single = bool(cfg.input.near or cfg.input.far)
    if single == bool(cfg.input.dir):
        raise ConfigError("task=infer needs input.near=FILE input.far=FILE, or input.dir=DIR "
                          "(a folder with one sub-folder per pair), not both")
    if single and not (cfg.input.near and cfg.input.far):
        raise ConfigError("task=infer needs both input.near and input.far")
    return single


def infer_preflight(cfg: DictConfig, out_dir: Path) -> None:
    """What can be refused before the run folder is touched or a model loaded: the
    options, the batch folder, and a single-pair run into a folder that already holds
    an earlier result (a batch re-run into its folder resumes instead)."""
    single = single_pair(cfg)
    working_resolution(cfg)
    check_choice("infer.heights", cfg.infer.heights, SHOT_HEIGHT_MODES)
    check_choice("infer.detail", cfg.infer.detail, DETAILS)
    check_choice("infer.fill", cfg.infer.fill, FILLS)
    if single:
        refuse_existing(out_dir, (REPORT, *CORE_OUTPUTS))
        return
    root = Path(cfg.input.dir).expanduser()
    if not root.exists():
        raise InputError(root, "input.dir not found (a folder with one sub-folder per pair)")
    if not root.is_dir():
        raise InputError(root, "input.dir is a file; expected a folder with one sub-folder "
                         "per pair (for one pair use input.near=... input.far=...)")


@register("task", "infer")
def infer_task(cfg: DictConfig, out_dir: Path) -> dict[str, Any]:
    """``input.near`` + ``input.far``, or ``input.dir`` (a folder of pair folders)."""
    single = single_pair(cfg)
    model = load_checkpoint(cfg)
    notes = check_distances(model, cfg)
    registrar = registry.build("registration", cfg.registration)
    if single:
        report = infer_pair(Path(cfg.input.near).expanduser(), Path(cfg.input.far).expanduser(),
                            out_dir, model, registrar, cfg, notes)
        print(f"nfp infer: {report['quality']['summary']} "
              f"(registration: {report['registration']['method']}, "
              f"{report['registration']['inliers']} inliers, "
              f"{report['registration']['rmse_px']:.2f} px)")
        for c in report["quality"]["checks"]:
            if c["level"] == "warn":
                print(f"  warning: {c['message']}")
        print(f"  outputs: {out_dir} (open preview.png or viewer.html)")
        return report
    summary = infer_batch(Path(cfg.input.dir).expanduser(), out_dir, model, registrar, cfg,
                          notes)
    print(f"nfp infer: {len(summary['done'])} done, {len(summary['skipped'])} already done, "
          f"{len(summary['failed'])} failed; summary: {out_dir / 'summary.json'}")
    if summary["failed"]:
        raise NfpError(f"{len(summary['failed'])} pair(s) failed: "
                       + "; ".join(f"{k}: {v}" for k, v in summary["failed"].items()))
    return summary


infer_task.preflight = infer_preflight  # type: ignore[attr-defined]  (nfp.app.runner.run calls it)
