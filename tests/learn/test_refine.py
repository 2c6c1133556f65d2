"""Test-time refinement (nfp.learn.refinement, plugins/refiner): fixed point, descent, budget,
parameters, wiring."""

from __future__ import annotations

import time

import pytest
import torch

import nfp
from nfp import plugins, registry
from nfp.app.loading import compose_config, load_model
from nfp.errors import ConfigError
from nfp.learn.data import quantize
from nfp.learn.fill import DEFAULT_FILL
from nfp.learn.inference import DEFAULT_SYMMETRIES, Estimate, estimate
from nfp.learn.refinement import (
    CaptureFacts,
    build,
    capture_targets,
    data_term,
    from_params,
    to_params,
)
from nfp.physics.render import capture_pair
from nfp.physics.svbrdf import SVBRDF

FACTS = CaptureFacts(2.414, 10.0)


def material(size: int = 32, index: int = 3) -> SVBRDF:
    plugins.discover()
    return registry.build("material", {"name": "procedural", "seed": 7919})(index, size)


def captures(m: SVBRDF) -> tuple[torch.Tensor, torch.Tensor]:
    """8-bit near/far captures ``(1, 3, H, W)`` of ``m``."""
    return tuple(quantize(t, FACTS.gamma, FACTS.bits) for t in
                 capture_pair(m, FACTS.h_near, FACTS.h_far))


def start(m: SVBRDF, near: torch.Tensor, far: torch.Tensor) -> Estimate:
    """An estimate holding ``m`` (the raw-target refiners use only its maps)."""
    return Estimate(m, near, far, relation=None)


@pytest.fixture(scope="module")
def model() -> nfp.learn.model.MaterialModel:
    return load_model("default")


def max_change(a: SVBRDF, b: SVBRDF) -> float:
    return max(float((x - y).abs().max()) for x, y in zip(a.maps().values(), b.maps().values(),
                                                          strict=True))


def test_params_round_trip() -> None:
    m = material()
    assert max_change(from_params(to_params(m)), m) < 1e-4


def test_true_maps_are_a_fixed_point(model) -> None:
    m = material()
    near, far = captures(m)
    assert float(data_term(m, capture_targets(near, far, start(m, near, far), FACTS, 1.0))) == 0
    out = build({"name": "maps", "iterations": [20, 20], "time_s": 600})(
        model, near, far, FACTS, start(m, near, far))
    assert max_change(out.svbrdf, m) < 1e-3
    assert out.report["iterations"] == 40 and out.report["data_after"] == 0


def test_free_positions_find_a_hand_held_shots_offsets(model) -> None:
    """Float captures from moved flash positions, the true maps as the start: with the
    positions fixed the refiner must bend the maps; with them free it recovers the offsets
    and fits better while the maps stay put."""
    from nfp.physics.render import colocated

    m = material(size=48)
    moved = torch.tensor([[0.15, -0.1, 0.5], [-0.2, 0.1, -0.8]])
    near, far = (colocated(m, (float(dx), float(dy), h + float(dz)), FACTS.lamp_intensity)
                 for (dx, dy, dz), h in zip(moved, (FACTS.h_near, FACTS.h_far), strict=True))
    facts = CaptureFacts(FACTS.h_near, FACTS.h_far, bits=0)
    spec = {"name": "maps", "iterations": [150], "time_s": 600,
            "prior": {"normal": 100, "diffuse": 100, "roughness": 100, "specular": 100}}
    fixed = build({**spec, "positions": "fixed"})(model, near, far, facts, start(m, near, far))
    free = build(spec)(  # positions free, position_prior 0: the defaults
        model, near, far, facts, start(m, near, far))
    assert "positions_moved" not in fixed.report
    found = torch.tensor(free.report["positions_moved"])
    assert (found - moved).abs().max() < 0.05  # found within 0.01 of each offset
    assert free.report["data_after"] < 0.3 * fixed.report["data_after"]
    assert max_change(free.svbrdf, m) < max_change(fixed.svbrdf, m)


def perturbed(m: SVBRDF) -> SVBRDF:
    return SVBRDF(m.n, (m.d * 0.7).clamp(0, 1), (m.r + 0.2).clamp(0, 1), (m.s * 1.5).clamp(0, 1))


def test_maps_refiner_lowers_the_data_term(model) -> None:
    m = material()
    near, far = captures(m)
    bad = perturbed(m)
    out = build({"name": "maps", "iterations": [30, 30], "prior": {}, "time_s": 600})(
        model, near, far, FACTS, start(bad, near, far))
    rep = out.report
    assert rep["data_after"] < 0.5 * rep["data_before"]
    assert out.svbrdf.resolution == m.resolution
    out.svbrdf.validate("refined")


def test_network_refiner_lowers_the_data_term_and_leaves_the_model(model) -> None:
    m = material()
    near, far = captures(m)
    est = estimate(model, near, far, FACTS.h_near, FACTS.h_far)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    # conf/refiner/network.yaml's lr: at 3e-4, 5 Adam steps on every weight can overshoot
    # (the session-25 default on this material: data term 0.093 -> 0.100)
    out = build({"name": "network", "iterations": 5, "lr": 1e-4, "time_s": 600})(
        model, near, far, FACTS, est)
    assert out.report["data_after"] < out.report["data_before"]
    assert out.report["iterations"] == 5
    assert all(torch.equal(before[k], v) for k, v in model.state_dict().items())
    assert all(not p.requires_grad or p.grad is None for p in model.parameters())


def test_network_refiner_re_estimates_with_the_options_of_its_estimate(model, monkeypatch
                                                                        ) -> None:
    from nfp_plugins.builtin.refiner import network

    near, far = captures(material(32))
    plain = estimate(model, near, far, FACTS.h_near, FACTS.h_far)
    assert (plain.symmetries, plain.fill) == (DEFAULT_SYMMETRIES, DEFAULT_FILL)
    est = estimate(model, near, far, FACTS.h_near, FACTS.h_far, symmetries=1, fill="none")
    seen, real = [], network.estimate

    def spy(*args, **kwargs):
        seen.append(args[8:])
        return real(*args, **kwargs)

    monkeypatch.setattr(network, "estimate", spy)
    build({"name": "network", "iterations": 1, "time_s": 600})(model, near, far, FACTS, est)
    assert seen == [(1, "none")]


def test_decoder_only_adapts_no_encoder_weight() -> None:
    from nfp_plugins.builtin.refiner.network import ENCODER_PARTS, trainable

    net = load_model("default").predictor
    chosen = {id(p) for p in trainable(net, "decoder")}
    names = [n for n, p in net.named_parameters() if id(p) in chosen]
    assert names and not any(part in n for n in names for part in ENCODER_PARTS)
    assert len(chosen) < len(list(net.parameters()))


@pytest.mark.parametrize("name", ["maps", "network", "scales"])
def test_time_budget_is_honoured(model, name: str) -> None:
    m = material(64)
    near, far = captures(m)
    t = time.perf_counter()
    est = estimate(model, near, far, FACTS.h_near, FACTS.h_far)
    unit = time.perf_counter() - t  # this machine's speed now: a loaded one is slower
    iters = [100_000] if name == "maps" else 100_000
    size = {"size": 64} if name == "scales" else {}
    t = time.perf_counter()
    out = build({"name": name, "iterations": iters, "time_s": 1.0, **size})(
        model, near, far, FACTS, est)
    assert out.report["stopped"] == "time" and out.report["iterations"] > 0
    # after the budget: at most the iteration under way (a forward and a backward pass of
    # the network, or less) and the final estimate
    assert time.perf_counter() - t < 1.0 + 1.0 + 8 * unit


def test_scales_refiner_undoes_a_global_error_of_d_r_s(model) -> None:
    """A start whose d, r, s are the truth's shifted as a whole (the refiner's own family,
    so the answer is known: the opposite shifts): the 7 numbers are found from float
    captures, and the normals are the start's."""
    import sys

    # the plugin's module as discovery loaded it (importing plugins/ again would register twice)
    apply_shift = sys.modules[type(build({"name": "scales"})).__module__].apply_shift
    m = material(size=32)
    near, far = capture_pair(m, FACTS.h_near, FACTS.h_far)
    facts = CaptureFacts(FACTS.h_near, FACTS.h_far, bits=0)
    wrong = torch.tensor([-0.4, -0.3, -0.5, 0.3, 0.4, 0.4, 0.4]).view(1, 7, 1, 1)
    bad = apply_shift(m, wrong)
    out = build({"name": "scales", "iterations": 150, "lr": 0.04, "size": 32, "shift_prior": 0,
                 "maps": ["diffuse", "roughness", "specular"], "positions": "fixed",
                 "time_s": 600})(model, near, far, facts, start(bad, near, far))
    found = out.report["shifts"]
    got = torch.tensor([*found["diffuse"], found["roughness"], *found["specular"]])
    assert (got + wrong.flatten()).abs().max() < 0.05, got
    assert max_change(out.svbrdf, m) < 0.1 * max_change(bad, m)
    assert out.svbrdf.n is bad.n and out.report["data_after"] < 0.1 * out.report["data_before"]
    # maps: [diffuse] fits d's 3 shifts only (here the only wrong ones) and keeps r and s
    dark = apply_shift(m, wrong * torch.tensor([1.0, 1, 1, 0, 0, 0, 0]).view(1, 7, 1, 1))
    only_d = build({"name": "scales", "iterations": 150, "lr": 0.04, "size": 32,
                    "shift_prior": 0, "maps": ["diffuse"], "positions": "fixed",
                    "time_s": 600})(model, near, far, facts, start(dark, near, far))
    shifts = only_d.report["shifts"]
    assert shifts["roughness"] == 0 and shifts["specular"] == [0, 0, 0]
    assert (torch.tensor(shifts["diffuse"]) + wrong.flatten()[:3]).abs().max() < 0.05
    for kept in ("r", "s"):
        torch.testing.assert_close(getattr(only_d.svbrdf, kept), getattr(dark, kept), atol=2e-4,
                                   rtol=0)


def test_scales_refiner_keeps_the_true_maps(model) -> None:
    m = material()
    near, far = captures(m)
    out = build({"name": "scales", "iterations": 20, "size": 32, "time_s": 600})(
        model, near, far, FACTS, start(m, near, far))
    assert max_change(out.svbrdf, m) < 1e-3 and out.report["data_after"] == 0


def test_large_images_refine_at_max_size(model) -> None:
    m = material(64)
    near, far = captures(m)
    out = build({"name": "maps", "iterations": [10], "max_size": 32, "prior": {}})(
        model, near, far, FACTS, start(perturbed(m), near, far))
    assert out.report["levels"] == [32] and out.report["data_px"] == 64  # reported at full size
    assert out.svbrdf.resolution == (64, 64)
    assert out.report["data_after"] < out.report["data_before"]
    out.svbrdf.validate("refined")


def test_chain_runs_its_steps_in_order(model) -> None:
    m = material()
    near, far = captures(m)
    est = estimate(model, near, far, FACTS.h_near, FACTS.h_far)
    steps = [{"name": "network", "iterations": 2, "time_s": 600},
             {"name": "maps", "iterations": [5], "time_s": 600}]
    out = build({"name": "chain", "steps": steps})(model, near, far, FACTS, est)
    rep = out.report
    assert [r["refiner"] for r in rep["steps"]] == ["network", "maps"]
    assert rep["iterations"] == 7 and rep["data_after"] < rep["data_before"]
    assert rep["steps"][1]["data_before"] == pytest.approx(rep["steps"][0]["data_after"])


@pytest.mark.parametrize("params, words", [
    ({"name": "maps", "lr": -1.0}, "refiner.lr"),
    ({"name": "maps", "iterations": [10, -1]}, "refiner.iterations"),
    ({"name": "maps", "prior": {"shine": 1.0}}, "unknown maps"),
    ({"name": "maps", "prior": {"normal": -1.0}}, ">= 0"),
    ({"name": "maps", "target": "denoized"}, "refiner.target"),
    ({"name": "maps", "time_s": 0}, "refiner.time_s"),
    ({"name": "maps", "steps": 3}, "its parameters are"),
    ({"name": "network", "layers": "encoder"}, "refiner.layers"),
    ({"name": "network", "iterations": 2.5}, "refiner.iterations"),
    ({"name": "chain", "steps": []}, "refiner.steps"),
    ({"name": "scales", "iterations": -1}, "refiner.iterations"),
    ({"name": "scales", "shift_prior": -0.1}, "refiner.shift_prior"),
    ({"name": "scales", "lr": 0}, "refiner.lr"),
    ({"name": "scales", "maps": ["normal"]}, "refiner.maps"),
    ({"name": "scales", "size": 4}, "refiner.size"),
    ({"name": "chain", "steps": [{"name": "maps", "lr": 0}]}, "refiner.lr"),
])
def test_bad_parameters_are_config_errors(params: dict, words: str) -> None:
    with pytest.raises(ConfigError, match=words.replace(".", r"\.").replace("(", r"\(")):
        build(params)


def test_python_api(model) -> None:
    m = material()
    near, far = captures(m)
    out = nfp.refine(model, near, far, name="maps", iterations=[3])
    assert out.report["refiner"] == "maps" and out.report["iterations"] == 3
    assert {"data_before", "data_after", "time_s"} <= set(out.report)
    assert nfp.refine(model, near, far, name="none").report == {"refiner": "none"}


def test_eval_labels_rows_by_refiner() -> None:
    from nfp.app.loading import build_method
    from nfp.evaluation.protocol import RefinedMethod

    method, label = build_method(compose_config(["task=eval", "checkpoint=default",
                                                 "refiner=maps"]))
    assert isinstance(method, RefinedMethod) and label == "default + refiner=maps"
    assert build_method(compose_config(["task=eval", "checkpoint=default"]))[1] == "default"
    method, label = build_method(compose_config(["task=eval", "checkpoint=default",
                                                 "refiner=maps", "infer.symmetries=4"]))
    assert method.symmetries == 4 and label == "default x4 symmetries + refiner=maps"
    method, label = build_method(compose_config(["task=eval", "checkpoint=default",
                                                 "infer.fill=none"]))
    assert method.fill == "none" and label == "default fill=none"
    # a bad inference option stops the run before any material (it failed each one)
    for bad, key in (("infer.fill=inpaint", r"infer\.fill"),
                     ("infer.symmetries=3", r"infer\.symmetries")):
        with pytest.raises(ConfigError, match=key + " must be one of"):
            build_method(compose_config(["task=eval", "checkpoint=default", bad]))
    with pytest.raises(ConfigError, match="refiner=maps refines"):
        build_method(compose_config(["task=eval", "baseline=mean", "refiner=maps"]))


def test_the_maps_refiners_code_default_prior_is_its_configs() -> None:
    from nfp.app.loading import group_config

    plugins.discover()
    cls = registry.get("refiner", "maps")
    assert dict(cls.default_prior) == dict(group_config("refiner", "maps")["prior"])
