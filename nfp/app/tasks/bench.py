"""``task=bench``: the benchmark suite (``python -m nfp task=bench hydra.run.dir=OUT``).

Sections (``task.sections``): end-to-end inference latency and peak memory of
``model=small`` and ``model=paper`` (each configuration in a fresh process), tiled
inference up to 4096 px (time per megapixel), renderer throughput, training iterations
per second per stage, the ``optim`` baseline against the feed-forward model, each test-time
refiner's time per material, the registration plugins at phone resolution, and the
measured matmul throughput against what each network achieves. ``bench.json`` and
``bench.md`` hold the figures, the machine and the performance targets, evaluated (not
asserted). See ``benchmarks/README.md``.
"""

from __future__ import annotations

import json
import tempfile
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torch import Tensor
from torch.utils.data import default_collate

from nfp import registry
from nfp.app.loading import compose_config, configured, load_model
from nfp.capture import registration as reg
from nfp.errors import ConfigError, NfpError
from nfp.evaluation.benchmarking import (
    ChildError,
    ChildResult,
    Timing,
    describe_machine,
    mib,
    run_child,
    table,
    time_call,
)
from nfp.evaluation.protocol import Scene, as_material
from nfp.io.outputs import StagedOutputs
from nfp.io.records import json_text
from nfp.learn import refinement
from nfp.learn.allocator import keep_freed_memory
from nfp.learn.data import dataset
from nfp.learn.detail import DEFAULT_DETAIL
from nfp.learn.inference import DEFAULT_SYMMETRIES, estimate, tile_starts
from nfp.learn.model import CONFIG_FILE, DEFAULT_MODEL, MaterialModel, resolve_device
from nfp.learn.nets.interfaces import PredictorInputs
from nfp.learn.nets.profile import count_macs, count_parameters
from nfp.learn.training import NfpModule
from nfp.physics.render import capture_pair
from nfp.physics.svbrdf import SVBRDF
from nfp.registry import register
from nfp.testing import synthetic as synth

T = TypeVar("T")
JSON_FILE, MD_FILE = "bench.json", "bench.md"
TRAIN_LR = 5e-4  # any value: the learning rate does not change the cost of a step
FAR_DIMMING = 0.15  # random far inputs are darker, like a far flash shot


# ---- models ------------------------------------------------------------------------
def shipped(name: str) -> bool:
    """Whether ``model=name`` is benchmarked with the shipped default model's weights."""
    return name == "small" and (DEFAULT_MODEL / CONFIG_FILE).is_file()


def weights_label(name: str) -> str:
    return "shipped default" if shipped(name) else "random init"


def architecture(name: str, overrides: Sequence[str]) -> MaterialModel:
    """A randomly initialised ``model=name`` with the NAFNet denoiser (plus ``overrides``)."""
    cfg = compose_config([f"model={name}", "denoiser=nafnet", *overrides])
    return load_model(cfg.predictor.name, config=cfg)


def bench_model(name: str, overrides: Sequence[str], device: torch.device) -> MaterialModel:
    """The shipped default model for ``model=small`` where it exists, else random weights."""
    model = load_model(DEFAULT_MODEL) if shipped(name) else architecture(name, overrides)
    return model.to(device).eval()


def random_pair(size: int, seed: int, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """Random near/far captures in [0, 1], ``(1, 3, size, size)`` each."""
    gen = torch.Generator().manual_seed(seed)
    near = torch.rand(1, 3, size, size, generator=gen)
    far = torch.rand(1, 3, size, size, generator=gen) * FAR_DIMMING
    return near.to(device), far.to(device)


def inference_job(model: str, size: int, tile: int, overlap: int, h_near: float, h_far: float,
                  overrides: list[str], seed: int, device: str,
                  symmetries: int = DEFAULT_SYMMETRIES,
                  detail: str = DEFAULT_DETAIL) -> Callable[[], Any]:
    """Child set-up of one inference configuration: the model and the inputs; the workload
    is :func:`nfp.learn.inference.estimate` (denoise, relation, predict; above the
    model's training resolution by ``detail``, tiled above ``tile``)."""
    dev = torch.device(device)
    torch.manual_seed(seed)
    net = bench_model(model, overrides, dev)
    near, far = random_pair(size, seed, dev)
    return lambda: estimate(net, near, far, h_near, h_far, tile=tile, overlap=overlap,
                            symmetries=symmetries, detail=detail)


# ---- the run -----------------------------------------------------------------------
@dataclass
class Section:
    """One section's results: ``columns`` are (header, row key) pairs for the table."""

    title: str
    columns: list[tuple[str, str]]
    rows: list[dict[str, Any]]
    notes: list[str] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)  # section-wide figures

    def markdown(self) -> str:
        body = table([h for h, _ in self.columns],
                     [[row.get(k) for _, k in self.columns] for row in self.rows])
        notes = "".join(f"\n{n}\n" for n in self.notes)
        return f"## {self.title}\n\n{body}{notes}"

    def to_json(self) -> dict[str, Any]:
        return {"title": self.title, **self.summary, "rows": self.rows, "notes": self.notes}


class Bench:
    """The settings of a run and the measuring primitives the sections share."""

    def __init__(self, cfg: DictConfig) -> None:
        self.cfg, self.opts = cfg, cfg.task
        self.device = resolve_device(cfg.device)
        self.threads = torch.get_num_threads()
        self.overrides = [str(o) for o in self.opts.overrides]
        self._children: dict[str, dict[str, Any]] = {}

    def timing(self, section: str) -> tuple[int, int]:
        """``(repeats, warmup)`` of a section: its own values, else the global ones."""
        node = self.opts.get(section) or {}
        pick = [node.get(k) if node.get(k) is not None else self.opts[k]
                for k in ("repeats", "warmup")]
        return int(pick[0]), int(pick[1])

    def step(self, label: str, measure: Callable[[], T], summary: Callable[[T], str]) -> T:
        """Run one measurement, showing it as one progress line."""
        print(f"[bench] {label} ...", end=" ", flush=True)
        value = measure()
        print(summary(value), flush=True)
        return value

    def time(self, section: str, label: str, fn: Callable[[], Any]) -> Timing:
        """Median time of ``fn`` in this process, with the section's repeats and warm-up."""
        repeats, warmup = self.timing(section)
        return self.step(f"{section}: {label}", lambda: time_call(fn, repeats, warmup,
                                                                  self.device),
                         lambda t: f"{t.median_s:.4g} s")

    def inference(self, section: str, model: str, size: int, detail: str | None = None
                  ) -> dict[str, Any]:
        """Time and memory of ``estimate`` on ``size`` px in a fresh process, as a row
        (``detail``: ``infer.detail`` unless given).

        Identical configurations (same repeats and warm-up) are measured once per run.
        """
        repeats, warmup = self.timing(section)
        params = {"model": model, "size": size, "tile": int(self.cfg.infer.tile),
                  "overlap": int(self.cfg.infer.overlap),
                  "symmetries": int(self.cfg.infer.symmetries),
                  "detail": detail or str(self.cfg.infer.detail),
                  "h_near": float(self.cfg.capture.near), "h_far": float(self.cfg.capture.far),
                  "overrides": self.overrides, "seed": int(self.cfg.seed)}
        key = json.dumps([params, repeats, warmup])
        if key not in self._children:
            def measure() -> ChildResult | str:
                try:
                    return run_child("nfp.app.tasks.bench:inference_job", params,
                                     device=str(self.device), repeats=repeats, warmup=warmup,
                                     threads=self.threads,
                                     timeout_s=float(self.opts.child_timeout_s))
                except ChildError as exc:
                    return f"failed: {exc}"

            res = self.step(f"{section}: model={model} {size} px (fresh process)", measure,
                            lambda r: r if isinstance(r, str) else
                            f"{r.timing.median_s:.4g} s, peak {mib(r.peak_rss_kib):.0f} MiB")
            self._children[key] = child_row(res, size)
        return {"model": model, "weights": weights_label(model), **self._children[key]}


def child_row(res: ChildResult | str, size: int) -> dict[str, Any]:
    """A table row of an inference child's result (or of its failure)."""
    if isinstance(res, str):
        return {"size": size, "status": res}
    t = res.timing
    return {"size": size, "status": "ok", "median_s": t.median_s, "times_s": t.times_s,
            "mpx_per_s": size * size / 1e6 / t.median_s,
            "setup_rss_mib": mib(res.setup_rss_kib), "peak_rss_mib": mib(res.peak_rss_kib),
            "increase_mib": mib(res.run_peak_rss_kib - res.setup_rss_kib),
            "peak_rss_kib": res.peak_rss_kib, "setup_rss_kib": res.setup_rss_kib,
            "ru_maxrss_kib": res.ru_maxrss_kib, "gpu_peak_mib": mib(res.gpu_peak_kib)}


MEMORY_COLUMNS = [("RSS after setup MiB", "setup_rss_mib"),
                  ("peak RSS MiB", "peak_rss_mib"), ("+ by inference MiB", "increase_mib"),
                  ("status", "status")]


# ---- sections ----------------------------------------------------------------------
def inference_section(b: Bench) -> Section:
    """End-to-end latency and peak memory per model and size, one process each."""
    small, paper = (list(b.opts.inference[k]) for k in ("sizes", "paper_sizes"))
    rows = []
    for model, sizes in (("small", small), ("paper", paper)):
        for size in sorted(set(small) | set(paper)):
            rows.append(b.inference("inference", model, size) if size in sizes else
                        {"model": model, "weights": weights_label(model), "size": size,
                         "status": "not run (see task.inference)"})
    return Section("Inference (end to end)", [
        ("model", "model"), ("weights", "weights"), ("px", "size"), ("s (median)", "median_s"),
        ("Mpx/s", "mpx_per_s"), *MEMORY_COLUMNS], rows, [
        f"`estimate()`: denoise + relation + predict, `infer.detail={b.cfg.infer.detail}` "
        f"above the model's training resolution, tile {b.cfg.infer.tile}, overlap "
        f"{b.cfg.infer.overlap}, random inputs; each configuration in a fresh process. "
        "Peak RSS is the child's VmHWM (`ru_maxrss_kib` in bench.json includes the "
        "parent's RSS at spawn)."])


def tiled_section(b: Bench) -> Section:
    """Tiled model=small inference: time per megapixel and its deviation from linear."""
    tile, overlap = int(b.cfg.infer.tile), int(b.cfg.infer.overlap)
    rows = []
    for size in sorted(int(s) for s in b.opts.tiled.sizes):
        row = b.inference("tiled", "small", size, detail="tiles")
        row["tiles"] = len(tile_starts(size, tile, overlap)) ** 2
        if row["status"] == "ok":
            row["s_per_mpx"] = row["median_s"] / (size * size / 1e6)
        rows.append(row)
    timed = [r for r in rows if "s_per_mpx" in r]
    for r in timed:  # relative to the smallest size: linear growth keeps s/Mpx constant
        r["deviation_pct"] = 100 * (r["s_per_mpx"] / timed[0]["s_per_mpx"] - 1)
    return Section("Tiled inference (model=small)", [
        ("px", "size"), ("tiles", "tiles"), ("s (median)", "median_s"), ("s/Mpx", "s_per_mpx"),
        ("vs linear %", "deviation_pct"), *MEMORY_COLUMNS], rows,
        [f"`infer.detail=tiles`, tile {tile}, overlap {overlap}; 'vs linear' compares s/Mpx "
         "with the smallest size. Sizes the inference section measured with the same "
         "settings are reused."])


def renderer_section(b: Bench) -> Section:
    """Pixels per second of a near+far capture pair, without and with gradients."""
    source = registry.build("material", b.cfg.material)
    h_near, h_far = float(b.cfg.capture.near), float(b.cfg.capture.far)
    rows = []
    for size in (int(s) for s in b.opts.renderer.sizes):
        maps = source(0, size).to(b.device)
        leaves = SVBRDF(*(t.clone().requires_grad_(True) for t in (maps.n, maps.d, maps.r,
                                                                    maps.s)))

        def plain(m: SVBRDF = maps) -> None:
            with torch.no_grad():
                capture_pair(m, h_near, h_far)

        def with_grad(m: SVBRDF = leaves) -> None:
            near, far = capture_pair(m, h_near, h_far)
            (near.sum() + far.sum()).backward()

        for grad, fn in ((False, plain), (True, with_grad)):
            t = b.time("renderer", f"{size} px, grad={grad}", fn)
            rows.append({"size": size, "grad": grad, "median_s": t.median_s,
                         "times_s": t.times_s, "mpx_per_s": size * size / 1e6 / t.median_s})
    return Section("Renderer (capture_pair)", [
        ("px", "size"), ("grad", "grad"), ("s (median)", "median_s"),
        ("Mpx/s", "mpx_per_s")], rows,
        ["One pixel = its near and its far sample; grad = forward + backward of the sum "
         "w.r.t. all four maps."])


def training_section(b: Bench) -> Section:
    """Training throughput per stage: the optimisation step on a prepared batch, the data
    preparation of a batch (materials generated per sample, as before the bank, and from a
    material bank), and crops per second end to end (data + step, one process)."""
    t_opts = b.opts.training
    batch_size, size = int(t_opts.batch), int(t_opts.resolution)
    # as task=train runs (the setting stays for the sections after this one)
    kept = bool(b.cfg.train.get("keep_freed_memory")) and keep_freed_memory()
    sample_size = int(t_opts.get("sample_size") or size)
    cfg = OmegaConf.merge(b.cfg, {"data": {"sample_size": sample_size}})
    sources = {"generated": dataset(cfg, "train", size, 10**6)}
    if int(t_opts.get("bank") or 0):
        sources["bank"] = dataset(OmegaConf.merge(cfg, {"data": {"bank": int(t_opts.bank)}}),
                                  "train", size, 10**6)
    data_s, batch = {}, None
    for name, ds in sources.items():
        counter = iter(range(10**6))

        def prepare(d: Any = ds, c: Any = counter) -> dict[str, Tensor]:
            return default_collate([d[next(c)] for _ in range(batch_size)])

        data_s[name] = b.time("training", f"data: {batch_size} x {size} px crops of "
                              f"{sample_size} px samples, {name}", prepare).median_s
        batch = batch or {k: v.to(b.device) for k, v in prepare().items()}
    model = architecture("small", b.overrides).to(b.device)
    rows = []
    with tempfile.TemporaryDirectory() as grid_dir, warnings.catch_warnings():
        # training_step logs through self.log, which only warns without a Trainer.
        warnings.filterwarnings("ignore", message=".*self.log.*")
        for stage in t_opts.stages:
            module = NfpModule(model, str(stage), lr=TRAIN_LR, lr_min=TRAIN_LR / 10,
                               max_steps=1000, render_weight=1.0, render_views=3,
                               grid_dir=grid_dir, seed=int(b.cfg.seed)).train()
            conf = module.configure_optimizers()
            opt, sched = conf["optimizer"], conf["lr_scheduler"]["scheduler"]

            def iteration(m: NfpModule = module, o: torch.optim.Optimizer = opt,
                          s: Any = sched) -> None:
                loss = m.training_step(batch, 0)
                o.zero_grad(set_to_none=True)
                loss.backward()
                o.step()
                s.step()

            t = b.time("training", f"stage={stage}, batch {batch_size} x {size} px",
                       iteration)
            for name, d in data_s.items():
                rows.append({"stage": str(stage), "data": name, "batch": batch_size,
                             "size": size, "median_s": t.median_s, "times_s": t.times_s,
                             "data_s": d, "crops_per_s": batch_size / (d + t.median_s)})
    summary = {}
    if "bank" in data_s:
        gen = {r["stage"]: r["crops_per_s"] for r in rows if r["data"] == "generated"}
        summary["bank_speedup"] = {r["stage"]: r["crops_per_s"] / gen[r["stage"]]
                                   for r in rows if r["data"] == "bank"}
    return Section("Training (model=small)", [
        ("stage", "stage"), ("data", "data"), ("batch", "batch"), ("px", "size"),
        ("step s", "median_s"), ("data s/batch", "data_s"), ("crops/s", "crops_per_s")],
        rows,
        [f"step = training_step + backward + Adam step + scheduler step on one prepared "
         f"batch (random initial weights, {b.threads} torch threads); data = building one "
         f"batch of crops from materials generated per sample ('generated') or cut from a "
         f"{t_opts.get('bank')}-material bank ('bank'); crops/s = batch / (data + step); "
         f"malloc keeps freed memory: {'yes' if kept else 'no'} (train.keep_freed_memory)."],
        summary | {"keep_freed_memory": kept})


def optim_section(b: Bench) -> Section:
    """Per-material time of the ``optim`` baseline against the feed-forward model=small."""
    o = b.opts.optim
    size = int(o.resolution)
    sample = dataset(b.cfg, "test", size, 1)[0]
    cap = b.cfg.capture
    scene = Scene(0, sample["near"][None], sample["far"][None], float(cap.near),
                  float(cap.far), float(cap.lamp_intensity), _material=as_material(sample["maps"]))
    given = {} if o.iterations is None else {"iterations": int(o.iterations)}
    baseline = registry.build("baseline", {"name": "optim", **given})
    slow = b.time("optim", f"optim baseline, {baseline.iterations} iterations, {size} px",
                  lambda: baseline(scene))
    model = bench_model("small", b.overrides, b.device)
    near, far = scene.near.to(b.device), scene.far.to(b.device)
    fast = b.time("optim", f"model=small estimate, {size} px",
                  lambda: estimate(model, near, far, scene.h_near, scene.h_far,
                                   tile=int(b.cfg.infer.tile), overlap=int(b.cfg.infer.overlap)))
    ratio = slow.median_s / fast.median_s
    rows = [{"method": f"optim ({baseline.iterations} iterations)", "size": size,
             "median_s": slow.median_s, "times_s": slow.times_s, "ratio": ratio},
            {"method": f"model=small ({weights_label('small')})", "size": size,
             "median_s": fast.median_s, "times_s": fast.times_s, "ratio": 1.0}]
    return Section("Optimisation baseline vs feed-forward", [
        ("method", "method"), ("px", "size"), ("s/material", "median_s"),
        ("x feed-forward", "ratio")], rows, [f"The optim baseline takes {ratio:.4g}x the "
                                            "feed-forward time per material."],
        {"ratio": ratio})


def refine_section(b: Bench) -> Section:
    """Seconds per material of each refiner (``conf/refiner/NAME.yaml``) on the shipped
    model's estimate of a test material's ideal capture."""
    o = b.opts.refine
    size = int(o.resolution)
    sample = dataset(b.cfg, "test", size, 1)[0]
    near, far = sample["near"][None].to(b.device), sample["far"][None].to(b.device)
    model = bench_model("small", b.overrides, b.device)
    facts = refinement.CaptureFacts.from_config(b.cfg)
    est = estimate(model, near, far, facts.h_near, facts.h_far, facts.exposure_ratio,
                   int(b.cfg.infer.tile), int(b.cfg.infer.overlap))
    rows = []
    for name in (str(n) for n in o.refiners):
        refiner = refinement.build(configured(name))
        reports: list[dict[str, Any]] = []
        t = b.time("refine", f"refiner={name}, {size} px",
                   lambda r=refiner, out=reports: out.append(
                       r(model, near, far, facts, est).report))
        rep = reports[-1]
        rows.append({"refiner": name, "size": size, "median_s": t.median_s,
                     "times_s": t.times_s, "iterations": rep.get("iterations"),
                     "data_before": rep.get("data_before"), "data_after": rep.get("data_after"),
                     "stopped": rep.get("stopped")})
    return Section("Test-time refinement", [
        ("refiner", "refiner"), ("px", "size"), ("s/material", "median_s"),
        ("iterations", "iterations"), ("data before", "data_before"),
        ("data after", "data_after"), ("stopped by", "stopped")], rows,
        [f"After the model=small ({weights_label('small')}) estimate; the refiners' own "
         "configs (iterations, time_s). Data term: L1 of gamma-encoded captures."])


def registration_scene(plugin: str, sample: np.ndarray, pad: int, rng: np.random.Generator
                       ) -> np.ndarray:
    """The set-up each plugin is made for: markers or a dark frame around the sample, or
    a plain table."""
    if plugin == "markers":
        return synth.marker_scene(sample, pad, rng)
    if plugin == "corner_box":
        return synth.framed_scene(sample, pad, rng, frame_px=max(4, min(sample.shape[:2]) // 10))
    return synth.table_scene(sample, pad, rng)


def registration_method(name: str, **params: Any) -> tuple[Callable | None, str]:
    """The plugin as ``registration=name`` configures it (``params`` over its config),
    ready to run, and ``""``; or None and why it is skipped (benchmarks/registration.py
    builds its methods here too).

    loftr loads its weights at the first pair: that happens here, outside the timing, and
    missing weights skip it.
    """
    if name not in registry.registry("registration"):
        return None, "skipped: not registered"
    try:
        node = compose_config([f"registration={name}"]).registration
        method = registry.build("registration", {**OmegaConf.to_container(node), **params})
        if name == "loftr":
            method.model()
    except (NfpError, OSError) as exc:
        why = exc.reason if isinstance(exc, reg.RegistrationError) else str(exc)
        return None, f"skipped: {why}"
    return method, ""


def registration_section(b: Bench) -> Section:
    """Seconds per registration of each plugin on synthetic pairs of phone-sized photos."""
    # A textured dielectric (stone): featureless metals are refused by feature matching.
    spec = {**OmegaConf.to_container(b.cfg.material, resolve=True), "kinds": ["stone"]}
    texture = registry.build("material", spec)(0, 512).d[0].permute(1, 2, 0).numpy()
    rows = []
    for width, height in ((int(w), int(h)) for w, h in b.opts.registration.sizes):
        near_shape = (height, width)
        rng = np.random.default_rng(int(b.cfg.seed))
        # One phone for both shots: the far one shows the sample at about half its size,
        # so with the table around it the far photo is about as large as the near one.
        H, far_shape = synth.random_view(rng, near_shape, scale=(0.5, 0.55), rotation_deg=15.0)
        pad = synth.preimage_pad(H, far_shape, near_shape)
        sample = synth.fit_texture(texture, near_shape)
        for plugin in (str(p) for p in b.opts.registration.plugins):
            row: dict[str, Any] = {"plugin": plugin, "size": f"{width}x{height}",
                                   "far": f"{far_shape[1]}x{far_shape[0]}"}
            rows.append(row)
            method, skipped = registration_method(plugin)
            if method is None:
                row["status"] = skipped
                continue
            pair = synth.synthetic_pair(registration_scene(plugin, sample, pad, rng), pad,
                                      near_shape, H, far_shape, rng)
            outcome: dict[str, Any] = {}

            def attempt(m: Callable = method, p: synth.SyntheticPair = pair,
                        out: dict[str, Any] = outcome) -> None:
                try:  # a failed registration is timed like a successful one
                    out["result"] = m(p.near, p.far)
                except reg.RegistrationError as exc:
                    out["error"] = exc.reason

            t = b.time("registration", f"{plugin}, {width}x{height}", attempt)
            row.update(median_s=t.median_s, times_s=t.times_s)
            if "result" in outcome:
                row["status"] = "ok"
                row["corner_error_px"] = reg.corner_error(outcome["result"].H, pair.H,
                                                          near_shape)
            else:
                row["status"] = f"failed: {outcome['error']}"
    return Section("Registration", [
        ("plugin", "plugin"), ("near", "size"), ("far", "far"), ("s (median)", "median_s"),
        ("corner error px", "corner_error_px"), ("status", "status")], rows,
        ["Synthetic pairs (nfp.testing.synthetic.synthetic_pair) of a procedural texture, each "
         "plugin on its own set-up (markers, a frame, or a plain table)."])


def matmul_section(b: Bench) -> Section:
    """Measured float32 matmul throughput, and the fraction of it each network achieves."""
    m = b.opts.matmul
    n, size = int(m.size), int(m.resolution)
    gen = torch.Generator().manual_seed(int(b.cfg.seed))
    x, y = (torch.randn(n, n, generator=gen).to(b.device) for _ in range(2))
    mm = b.time("matmul", f"torch.mm {n}x{n} float32", lambda: torch.mm(x, y))
    peak = 2 * n**3 / mm.median_s
    near, far = random_pair(size, int(b.cfg.seed), b.device)
    rows = []
    for name in ("small", "paper"):
        model = bench_model(name, b.overrides, b.device)
        with torch.no_grad():
            rel = model.relation(near, far, float(b.cfg.capture.near), float(b.cfg.capture.far),
                                 1.0)
        nets = {"denoiser": (model.denoiser, (near, far)),
                "predictor": (model.predictor, (PredictorInputs(near, far, near, far, rel),))}
        for part, (net, inputs) in nets.items():
            if count_parameters(net) == 0:  # denoiser=none: nothing to measure
                continue
            macs = count_macs(net, *inputs)
            with torch.no_grad():
                t = b.time("matmul", f"model={name} {part} forward, {size} px",
                           lambda net=net, inputs=inputs: net(*inputs))
            rows.append({"model": name, "net": part, "size": size, "gmacs": macs / 1e9,
                         "median_s": t.median_s, "times_s": t.times_s,
                         "gflops": 2 * macs / t.median_s / 1e9,
                         "fraction": 2 * macs / t.median_s / peak})
    return Section("Matmul throughput and arithmetic intensity", [
        ("model", "model"), ("net", "net"), ("px", "size"), ("GMACs", "gmacs"),
        ("s (median)", "median_s"), ("GFLOP/s", "gflops"), ("of matmul", "fraction")], rows,
        [f"torch.mm {n}x{n} float32: {peak / 1e9:.4g} GFLOP/s (median). GFLOP/s of a network"
         " = 2 x convolution MACs / forward time."],
        {"matmul_gflops": peak / 1e9, "matmul_times_s": mm.times_s})


SECTIONS: dict[str, Callable[[Bench], Section]] = {
    "inference": inference_section,
    "tiled": tiled_section,
    "renderer": renderer_section,
    "training": training_section,
    "optim": optim_section,
    "refine": refine_section,
    "registration": registration_section,
    "matmul": matmul_section,
}


# ---- targets and report ------------------------------------------------------------
def evaluate_targets(t: DictConfig, sections: dict[str, Section]) -> list[dict[str, Any]]:
    """The performance targets against the measurements (``met`` is None if unmeasured)."""

    def ok_rows(name: str) -> list[dict[str, Any]]:
        return [r for r in (sections[name].rows if name in sections else [])
                if r.get("status") == "ok"]

    latency = {(r["model"], r["size"]): r["median_s"] for r in ok_rows("inference")}
    small, paper = (latency.get((m, int(t.latency_size))) for m in ("small", "paper"))
    tiled = ok_rows("tiled")
    refine_s = [r["median_s"] for r in (sections["refine"].rows if "refine" in sections else [])]
    big = next((r for r in tiled if r["size"] == int(t.tiled_size)), None)
    checks: list[tuple[str, float | None, str, Callable[[float], bool]]] = [
        (f"model=small end-to-end at {t.latency_size} px (s)", small, f"< {t.latency_s}",
         lambda v: v < t.latency_s),
        (f"tiled {t.tiled_size} px peak memory (GB)",
         None if big is None else big["peak_rss_kib"] * 1024 / 1e9, f"< {t.tiled_peak_gb}",
         lambda v: v < t.tiled_peak_gb),
        ("tiled time vs pixel count: largest deviation from linear (%)",
         max(abs(r["deviation_pct"]) for r in tiled) if len(tiled) > 1 else None,
         f"<= {t.linear_pct}", lambda v: v <= t.linear_pct),
        (f"model=paper time / model=small time at {t.latency_size} px",
         None if small is None or paper is None else paper / small, f">= {t.speedup}",
         lambda v: v >= t.speedup),
        ("slowest refiner, s per material", max(refine_s) if refine_s else None,
         f"<= {t.refine_s}", lambda v: v <= t.refine_s),
    ]
    return [{"name": name, "measured": value, "target": text,
             "met": None if value is None else bool(test(value))}
            for name, value, text, test in checks]


def header(machine: dict[str, Any], cfg: DictConfig) -> str:
    """The machine and the run's settings."""
    return (table(["machine", ""], [[k, v] for k, v in machine.items()])
            + f"\nmodel=small: {weights_label('small')} weights; median of {cfg.task.repeats} "
            f"runs after {cfg.task.warmup} warm-up runs (unless a section sets its own).\n")


def report(head: str, sections: dict[str, Section], targets: list[dict[str, Any]]) -> str:
    """``bench.md``: the machine, one table per section, the targets."""
    goals = table(["target", "measured", "goal", "met"],
                  [[g["name"], g["measured"], g["target"],
                    "not measured" if g["met"] is None else ("yes" if g["met"] else "NO")]
                   for g in targets])
    parts = [f"# nfp benchmark\n\n{head}", *(s.markdown() for s in sections.values()),
             f"## Targets\n\n{goals}"]
    return "\n".join(parts)


@register("task", "bench")
def bench_task(cfg: DictConfig, out_dir: Path) -> dict[str, Any]:
    """Run the ``task.sections``; write ``bench.json`` and ``bench.md``; return the record."""
    out_dir = Path(out_dir)
    names = [str(s) for s in cfg.task.sections]
    unknown = sorted(set(names) - set(SECTIONS))
    if unknown:
        raise ConfigError(f"task.sections: unknown {unknown}; known: {', '.join(SECTIONS)}")
    clash = [f for f in (JSON_FILE, MD_FILE) if (out_dir / f).exists()]
    if clash:  # fail now, not after an hour of measuring
        raise ConfigError(f"{out_dir / clash[0]} already exists from an earlier run: "
                          "choose another hydra.run.dir")
    b = Bench(cfg)
    machine = describe_machine(b.device)
    head = header(machine, cfg)
    print(head, flush=True)
    sections: dict[str, Section] = {}
    for name in names:
        sections[name] = SECTIONS[name](b)
        print("\n" + sections[name].markdown(), flush=True)
    targets = evaluate_targets(cfg.task.targets, sections)
    md = report(head, sections, targets)
    print(md[md.index("## Targets"):], flush=True)
    record = {"machine": machine,
              "settings": {"sections": names, "repeats": int(cfg.task.repeats),
                           "warmup": int(cfg.task.warmup), "device": str(b.device),
                           "tile": int(cfg.infer.tile), "overlap": int(cfg.infer.overlap),
                           "symmetries": int(cfg.infer.symmetries),
                           "overrides": b.overrides, "small_weights": weights_label("small"),
                           "task": OmegaConf.to_container(cfg.task, resolve=True)},
              "sections": {k: s.to_json() for k, s in sections.items()},
              "targets": targets}
    with StagedOutputs(out_dir) as out:
        out.path(JSON_FILE).write_text(json_text(record))
        out.path(MD_FILE).write_text(md)
    return record
