"""Benchmark of the registration plugins on synthetic pairs with a known homography.

    python benchmarks/registration.py [--size 1024] [--trials 10] [--setups flash ...]
        [--out bench_registration.json]

Textures: the rendering and diffuse panels of the Deschaintre 2018 files in the shared
folder (one file per material mix, panels alternating), upsampled to ``--size``; they
stand in for photographs of real samples (procedural materials when the shared folder
is absent). Each texture is photographed ``--trials`` times from random hand-held far
views (nfp.testing.synthetic.random_view: scale change 0.5-2x, rotation up to 30 deg,
perspective, a table around the sample; the far shot frames about the same area), with
an exposure change, the flash falloff, sensor noise and JPEG compression. Setups:
``table`` (the sample on a table: sift, sift without its final ECC polish, sift without
its perspective prior, loftr, and the plain OpenCV SIFT + MAGSAC reference),
``markers`` (AprilTags printed around the sample: markers), ``frame`` (a frame just
outside the near photo, or visible at its edges, dark or light to contrast with the
sample: corner_box), ``flash`` (the table setup's methods on flash photos: each material
of the same files, its maps resized to ``--size``, rendered by the near and the far
flash from hand-held positions, CONVENTIONS section 5, and framed by a pinhole camera:
:func:`nfp.testing.simulate.handheld_photos`; the near flash lights the centre far
brighter than the rest and relief from the side) and ``tilted`` (the flash setup with
each camera turned from looking straight down by angles about its axes drawn from
N(0, 2 deg^2): the perspective a hand-held phone adds).

The plugins are built as their configs say (``conf/registration/NAME.yaml``) by
``registration_method`` of ``task=bench``, whose registration section times the same
plugins on one pair per phone size; this script measures their accuracy.

Per plugin: failures, gross errors (corner error > 5 px), mean / median / max corner
error (px, near image) over the registered pairs, median time per pair, and the time
(and error) of one pair at ``--full-size``. Writes the table to stdout and everything to
``--out`` (JSON, atomically).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch.nn.functional as F

import nfp.plugins
from nfp import registry
from nfp.app.loading import compose_config
from nfp.app.tasks.bench import registration_method
from nfp.capture import registration as R
from nfp.errors import exit_on_error
from nfp.io import atomic_write, load_deschaintre_panels
from nfp.io.maps import load_deschaintre
from nfp.physics.svbrdf import SVBRDF
from nfp.testing import synthetic as synth
from nfp.testing.simulate import handheld_photos

GROSS_PX = 5.0
# A method maps (near, far, what the setup drew) to a far -> near H, or raises.
Method = Callable[[np.ndarray, np.ndarray, dict[str, str]], np.ndarray]
NO_ECC = "sift without the ECC polish"
NO_PRIOR = "sift without the perspective prior"
FEATURES = ("plain OpenCV SIFT + MAGSAC", NO_ECC, NO_PRIOR, "sift", "loftr")
SETUPS = {"table": FEATURES, "markers": ("markers",), "frame": ("corner_box",),
          "flash": FEATURES, "tilted": FEATURES}
FLASH_SETUPS = {"flash": 0.0, "tilted": 2.0}  # each camera's tilt std (degrees per axis)
FAR_SHARE = 0.6  # of the far photo's side the sample fills in the flash setups


def plain_sift_magsac(near: np.ndarray, far: np.ndarray, setup: dict[str, str]) -> np.ndarray:
    """The reference: OpenCV SIFT at full size, ratio test 0.75, MAGSAC++, nothing else."""
    sift = cv2.SIFT_create()
    kn, dn = sift.detectAndCompute(R.to_gray8(near), None)
    kf, df = sift.detectAndCompute(R.to_gray8(far), None)
    if dn is None or df is None or len(kn) < 2 or len(kf) < 2:
        raise RuntimeError("too few keypoints")
    good = [m for m, n in (p for p in cv2.BFMatcher().knnMatch(df, dn, k=2) if len(p) == 2)
            if m.distance < 0.75 * n.distance]
    if len(good) < 4:
        raise RuntimeError("too few matches")
    src = np.float32([kf[m.queryIdx].pt for m in good])
    dst = np.float32([kn[m.trainIdx].pt for m in good])
    H, _ = cv2.findHomography(src, dst, cv2.USAC_MAGSAC)
    if H is None:
        raise RuntimeError("no homography")
    return H


def methods() -> tuple[dict[str, Method], dict[str, str]]:
    """The benchmarked methods, each as its config builds it (task=bench's
    ``registration_method``), and those skipped with the reason."""
    out: dict[str, Method] = {"plain OpenCV SIFT + MAGSAC": plain_sift_magsac}
    skipped = {}
    built = {"sift": registration_method("sift"), "loftr": registration_method("loftr"),
             "markers": registration_method("markers"),
             NO_ECC: registration_method("sift", refine_side=None),
             NO_PRIOR: registration_method("sift", perspective_std=None),
             **{f"corner_box:{c}": registration_method("corner_box", frame=c)
                for c in ("dark", "light")}}
    for name, (plugin, why) in built.items():
        if plugin is None:
            skipped[name.split(":")[0]] = why
        elif not name.startswith("corner_box"):
            out[name] = lambda near, far, setup, p=plugin: p(near, far).H
    if "corner_box" not in skipped:
        out["corner_box"] = lambda near, far, setup: built[f"corner_box:{setup['frame']}"][0](
            near, far).H
    return out, skipped


def mix_files(shared: Path, count: int) -> list[Path]:
    """The first ``count`` Deschaintre files of the shared folder, one per material mix
    (the middle part of the name); none without the folder."""
    first: dict[str, Path] = {}
    for f in sorted((shared / "data" / "deschaintre2018").glob("*.png")):
        first.setdefault(f.name.split(";")[1], f)
    return list(first.values())[:count]


def textures(shared: Path, count: int) -> tuple[list[tuple[str, np.ndarray]], str]:
    """``count`` linear ``(S, S, 3)`` textures and where they come from."""
    files = mix_files(shared, count)
    if files:
        out = []
        for i, f in enumerate(files):
            panel = "rendering" if i % 2 == 0 else "diffuse"
            img = load_deschaintre_panels(f)[panel]
            out.append((f"{f.name.split(';')[1]}:{panel}",
                        img ** 2.2 if panel == "rendering" else img))  # renderings: sRGB
        return out, f"Deschaintre 2018 panels from {shared}"
    material = registry.build("material", {"name": "procedural", "seed": 3,
                                           "kinds": ["bricks", "tiles", "wood", "stone",
                                                     "leather", "marble", "flagstone"]})
    out = []
    for i in range(count):
        s = material(i, 256)
        out.append((f"procedural:{material.describe(i)[0]}",
                    s.d[0].permute(1, 2, 0).numpy() * (0.5 + 0.5 * s.n[0, 2:].permute(1, 2, 0)
                                                       .numpy())))
    return out, "procedural materials (no shared folder)"


def materials(shared: Path, count: int) -> list[SVBRDF]:
    """The SVBRDFs of the textures' files (:func:`textures`: one per material mix), or
    procedural ones without the shared folder."""
    files = mix_files(shared, count)
    if files:
        return [load_deschaintre(f) for f in files]
    material = registry.build("material", {"name": "procedural", "seed": 3})
    return [material(i, 256) for i in range(count)]


def flash_pair(material: SVBRDF, size: int, capture: Any, noise: Any,
               seed: list[int], tilt_std_deg: float = 0.0) -> tuple[synth.SyntheticPair, dict]:
    """Phone photos of ``material`` (resized to ``size`` px) from hand-held positions
    around the ``capture`` config's heights, offset as the ``noise`` config's hand-held
    draws are (CONVENTIONS section 5), decoded to linear RGB, and the true homography.
    With ``tilt_std_deg``, each camera is also turned from looking straight down by
    angles about its x and y axes drawn from N(0, ``tilt_std_deg``^2) (the same positions
    as without)."""
    rng = np.random.default_rng(seed)
    m = SVBRDF.from_network(F.interpolate(material.to_network(), size=(size, size),
                                          mode="bilinear", align_corners=False))
    heights = float(capture.near), float(capture.far)
    xy, z, floor = float(noise.xy_std), float(noise.z_std), float(noise.min_height)
    near_pos, far_pos = ((float(rng.normal(0, xy)), float(rng.normal(0, xy)),
                          max(h + float(rng.normal(0, z)), floor * h)) for h in heights)
    photo_seed = int(rng.integers(2**31))
    tilts = (tuple(map(tuple, rng.normal(0, tilt_std_deg, (2, 2)))) if tilt_std_deg > 0
             else None)
    sim = handheld_photos(m, *heights, seed=photo_seed,
                          lamp_intensity=float(capture.lamp_intensity), near_position=near_pos,
                          far_position=far_pos, zoom=FAR_SHARE * far_pos[2] / near_pos[2],
                          exposure_drift=0.0, tilts_deg=tilts)
    near, far = ((x / 255.0).astype(np.float32) ** 2.2 for x in (sim.near, sim.far))
    return synth.SyntheticPair(near, far, sim.H), {}


def scene(setup: str, sample: np.ndarray, pad: int, rng: np.random.Generator,
          trial: int) -> tuple[np.ndarray, dict[str, str]]:
    """The world to photograph, and what was drawn (the frame's colour)."""
    if setup == "markers":
        return synth.marker_scene(sample, pad, rng), {}
    if setup == "frame":
        # The frame just outside the near photo (even trials) or visible at its edges;
        # dark on a light ground, or light on a dark ground, whichever contrasts more
        # with the sample along its edges (as one would choose it).
        band = max(16, sample.shape[1] // 16)
        lum = R.luminance(sample)
        edge = np.concatenate([lum[:band].ravel(), lum[-band:].ravel(), lum[:, :band].ravel(),
                               lum[:, -band:].ravel()])
        dark = np.percentile(edge, 5) / 0.02 >= 0.95 / max(np.percentile(edge, 95), 1e-3)
        levels = (0.02, 0.6) if dark else (0.95, 0.05)
        world = synth.framed_scene(sample, pad, rng, frame_px=band,
                               inset_px=0 if trial % 2 == 0 else band // 3,
                               frame_level=levels[0], ground_level=levels[1])
        return world, {"frame": "dark" if dark else "light"}
    return synth.table_scene(sample, pad, rng), {}


def make_pair(setup: str, texture: np.ndarray, shape: tuple[int, int], seed: list[int],
              trial: int) -> tuple[synth.SyntheticPair, dict[str, str]]:
    rng = np.random.default_rng(seed)
    H, far_shape = synth.random_view(rng, shape)
    pad = max(synth.preimage_pad(H, far_shape, shape), shape[1] // 8)
    world, drawn = scene(setup, synth.fit_texture(texture, shape), pad, rng, trial)
    return synth.synthetic_pair(world, pad, shape, H, far_shape, rng), drawn


def full_size_pair(setup: str, texture: np.ndarray, full: tuple[int, int],
                   seed: int) -> tuple[synth.SyntheticPair, dict[str, str]]:
    """A near and a far photo both of ``full`` ``(h, w)`` (a camera's frame)."""
    rng = np.random.default_rng([seed, 99])
    H, far_shape = synth.random_view(rng, full, scale=(0.8, 0.8), rotation_deg=10,
                                 margin=(0.05, 0.05))
    to_full = R.scale_matrix(far_shape, full)  # the far frame resized to the camera's
    H = H @ np.linalg.inv(to_full)
    pad = synth.preimage_pad(H, full, full)
    world, drawn = scene(setup, synth.fit_texture(texture, full), pad, rng, 1)
    return synth.synthetic_pair(world, pad, full, H, full, rng), drawn


def run(method: Method, case: tuple[synth.SyntheticPair, dict[str, str]]
        ) -> tuple[float | None, float, str]:
    """Corner error (``None``: failed), seconds, and the failure reason."""
    pair, drawn = case
    t0 = time.perf_counter()
    try:
        H = method(pair.near, pair.far, drawn)
    except (R.RegistrationError, RuntimeError, cv2.error) as e:
        return None, time.perf_counter() - t0, str(e).splitlines()[0]
    return R.corner_error(H, pair.H, pair.near.shape), time.perf_counter() - t0, ""


def summary(errors: list[float | None], seconds: list[float]) -> dict[str, Any]:
    ok = np.array([e for e in errors if e is not None])
    stats = ({"mean_px": float(ok.mean()), "median_px": float(np.median(ok)),
              "max_px": float(ok.max())} if len(ok) else
             {"mean_px": None, "median_px": None, "max_px": None})
    return {"pairs": len(errors), "failed": len(errors) - len(ok),
            "gross": int((ok > GROSS_PX).sum()), **stats,
            "median_s": float(np.median(seconds))}


def fmt(v: float | None, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def table(rows: list[dict[str, Any]], size: int, full: tuple[int, int]) -> str:
    head = (f"| method | setup | pairs | failed | gross (>{GROSS_PX:g} px) | mean px | "
            f"median px | max px | s/pair @{size} | s @{full[1]}x{full[0]} (error px) |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        if "skipped" in r:
            lines.append(f"| {r['method']} | {r['setup']} | {r['skipped']} |" + " |" * 7)
            continue
        fr = r["full_size"]
        full = ("-" if fr["seconds"] is None else
                f"{fr['seconds']:.2f} ({fmt(fr['error_px'], 2)})")
        lines.append(
            f"| {r['method']} | {r['setup']} | {r['pairs']} | {r['failed']} | {r['gross']} | "
            f"{fmt(r['mean_px'])} | {fmt(r['median_px'])} | {fmt(r['max_px'])} | "
            f"{r['median_s']:.2f} | {full} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=1024, help="near photo side (px)")
    ap.add_argument("--trials", type=int, default=10, help="random far views per texture")
    ap.add_argument("--textures", type=int, default=12, help="textures (Deschaintre files)")
    ap.add_argument("--full-size", default="4032x3024", help="WxH of the timing pair")
    ap.add_argument("--shared", type=Path, default=Path(os.environ.get(
        "NFP_SHARED_DIR", Path(__file__).resolve().parents[2] / "shared")))
    ap.add_argument("--setups", nargs="+", choices=list(SETUPS), default=list(SETUPS),
                    help="the setups to run (default: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("bench_registration.json"))
    args = ap.parse_args(argv)
    try:
        fw, fh = (int(v) for v in args.full_size.lower().split("x"))
    except ValueError:
        ap.error(f"--full-size must be WxH in pixels (e.g. 4032x3024), got {args.full_size!r}")
    nfp.plugins.discover()
    available, skipped = methods()
    texs, source = textures(args.shared, args.textures)
    mats = materials(args.shared, args.textures) if FLASH_SETUPS.keys() & set(args.setups) else []
    cfg = compose_config(["noise=handheld"])
    rows: list[dict[str, Any]] = []
    setups = {k: v for k, v in SETUPS.items() if k in args.setups}
    for s_idx, (setup, names) in enumerate(setups.items()):
        names = [n for n in names if n in available]
        results: dict[str, list[tuple[float | None, float, str]]] = {n: [] for n in names}
        for t_idx, (_, tex) in enumerate(texs):
            for trial in range(args.trials):  # one pair at a time: far photos are large
                seed = [args.seed, t_idx, trial]
                pair = (flash_pair(mats[t_idx], args.size, cfg.capture, cfg.noise, seed,
                                   FLASH_SETUPS[setup]) if setup in FLASH_SETUPS else
                        make_pair(setup, tex, (args.size, args.size), seed, trial))
                for name in names:
                    results[name].append(run(available[name], pair))
        # the full-size timing pair: a camera's frame on a table (not rendered by the flash)
        full = None if setup in FLASH_SETUPS else full_size_pair(setup, texs[0][1], (fh, fw),
                                                                 args.seed)
        for name in SETUPS[setup]:
            if name not in available:
                rows.append({"method": name, "setup": setup, "skipped": skipped[name]})
                continue
            res = results[name]
            f_err, f_s, f_why = (None, None, "") if full is None else run(available[name],
                                                                          full)
            rows.append({"method": name, "setup": setup,
                         **summary([r[0] for r in res], [r[1] for r in res]),
                         "full_size": {"shape": [fh, fw], "seconds": f_s, "error_px": f_err,
                                       "failure": f_why},
                         "per_pair": [{"texture": texs[i // args.trials][0], "error_px": e,
                                       "seconds": round(t, 4), "failure": why}
                                      for i, (e, t, why) in enumerate(res)]})
        del full
        print(f"[{s_idx + 1}/{len(setups)}] {setup}: done", flush=True)
    report = {"size": args.size, "trials": args.trials, "textures": [n for n, _ in texs],
              "texture_source": source, "gross_px": GROSS_PX, "rows": rows}
    with atomic_write(args.out) as tmp:
        tmp.write_text(json.dumps(report, indent=1))
    print(table(rows, args.size, (fh, fw)))
    print(f"wrote {args.out}")
    return report


if __name__ == "__main__":
    exit_on_error("registration", main)
