"""``nfp.load_model``: every kind of spec, released weights of both variants, clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

import nfp
from nfp import registry
from nfp.app import runner as app
from nfp.app.loading import compose_config, load_checkpoint, load_model
from nfp.errors import ConfigError, InputError
from nfp.learn.model import MaterialModel, blend_models, is_bundle, save_bundle
from nfp.learn.nets.nafnet import NAFUNet, TwoBranchNet
from nfp.learn.nets.profile import count_parameters
from nfp.plugins import discover
from tests.evaluation.test_eval import tiny_cfg

discover()
SMALL = {"width": 8, "enc_blocks": [1, 1, 1, 1], "middle_blocks": 1, "dec_blocks": [1, 1, 1, 1]}
RELEASE = "nfplight_reference"


def net_weights(model: MaterialModel) -> torch.Tensor:
    return model.predictor.net.intro_albedo.weight


@pytest.fixture(scope="module")
def released(tmp_path_factory) -> dict[str, Path]:
    """Release-format files of random weights: ``net_g_syn.pth`` (``{"params"}``, ``module.``
    prefixes), ``net_g_real.pth`` (``{"state_dict"}``) and ``net_denoise_real.pth`` (raw)."""
    folder = tmp_path_factory.mktemp("release")
    torch.manual_seed(0)
    syn = registry.build("predictor", {"name": RELEASE, "variant": "syn"}).net.state_dict()
    real = registry.build("predictor", {"name": RELEASE, "variant": "real"}).net.state_dict()
    files = {"syn": folder / "net_g_syn.pth", "real": folder / "net_g_real.pth",
             "denoiser": folder / "net_denoise_real.pth"}
    torch.save({"params": {f"module.{k}": v for k, v in syn.items()}}, files["syn"])
    torch.save({"state_dict": real}, files["real"])
    sizes = compose_config(["model=paper"]).model
    torch.save(NAFUNet(12, 6, sizes).state_dict(), files["denoiser"])
    return files


@pytest.fixture(scope="module")
def bundle(tmp_path_factory) -> tuple[MaterialModel, Path]:
    torch.manual_seed(1)
    model = load_model("two_branch")
    return model, save_bundle(model, tmp_path_factory.mktemp("bundle") / "bundle")


@pytest.mark.parametrize("variant", ["syn", "real"])
def test_a_released_file_loads_on_its_own_with_the_variant_read_off_it(variant, released):
    model = nfp.load_model(released[variant])
    assert model.config["predictor"]["name"] == RELEASE and model.predictor.variant == variant
    assert model.config["relation"]["name"] == "reference"
    assert model.config["denoiser"]["name"] == "none"
    state = torch.load(released[variant], weights_only=True)
    blob = state.get("params") or state["state_dict"]
    torch.testing.assert_close(net_weights(model), blob[next(k for k in blob
                                                             if "intro_albedo.weight" in k)])
    svbrdf = model.predict(torch.rand(1, 3, 32, 32), torch.rand(1, 3, 32, 32) * 0.1)
    svbrdf.validate("prediction of released weights")


def test_the_release_denoiser_file_loads_into_a_nafnet_denoiser(released):
    model = nfp.load_model(released["real"], denoiser_weights=released["denoiser"])
    assert model.config["denoiser"]["name"] == "nafnet"
    want = torch.load(released["denoiser"], weights_only=True)
    for key, value in model.denoiser.net.state_dict().items():
        assert torch.equal(value, want[key]), key
    with pytest.raises(InputError, match="model without a denoiser network") as err:
        load_model(RELEASE, denoiser_weights=released["denoiser"],  # a config without one
                   config=compose_config([f"predictor={RELEASE}", "denoiser=none"]))
    assert str(released["denoiser"]) in str(err.value)


def test_task_eval_takes_a_released_file(released, tmp_path):
    """``task=eval checkpoint=net_g_syn.pth`` (issue 14: refused as 'not a bundle')."""
    cfg = tiny_cfg(f"checkpoint={released['syn']}")
    record = app.run(cfg, tmp_path / "eval")
    assert record["count"] == 3 and not record["failures"]
    assert record["method"] == str(released["syn"])
    assert (tmp_path / "eval" / "table.md").is_file()
    assert torch.equal(net_weights(load_checkpoint(cfg)),
                       net_weights(load_model(released["syn"])))


def test_every_other_spec_kind_loads(bundle, released):
    small, folder = bundle
    for spec in (folder, str(folder), folder / "config.json", folder / "weights.safetensors"):
        loaded = load_model(spec)
        for a, b in zip(small.state_dict().values(), loaded.state_dict().values(), strict=True):
            assert torch.equal(a, b), spec
    shipped = load_model("predictor_only")
    assert shipped.config["denoiser"]["name"] == "none"
    default = load_model("default")
    assert torch.equal(net_weights(load_model(None)), net_weights(default))  # no spec: default
    assert not torch.equal(net_weights(default), net_weights(shipped))
    ref = load_model(RELEASE)  # a predictor name: its preset, random weights
    assert ref.predictor.variant == "syn" and ref.config["model"]["width"] == 32
    assert count_parameters(ref.predictor) == pytest.approx(64.1e6, rel=0.005)
    named = load_model(RELEASE, weights=released["real"])  # name + weights: variant read too
    torch.testing.assert_close(net_weights(named), net_weights(load_model(released["real"])))
    over = load_model("two_branch", weights=folder)  # weights from one of our bundles
    assert torch.equal(net_weights(over), net_weights(small))


def test_a_run_config_that_names_the_predictor_is_used(tmp_path):
    """``predictor=nfplight_reference relation.window=20 ...`` count for released weights;
    the variant still comes from the weights."""
    pth = tmp_path / "small_real.pth"
    torch.save({"params": TwoBranchNet(30, 3, SMALL).state_dict()}, pth)
    sizes = [f"predictor.sizes.{k}={v}" for k, v in SMALL.items()]
    cfg = compose_config([f"predictor={RELEASE}", "predictor.variant=syn", *sizes,
                          "relation=reference", "relation.window=20", "denoiser=none"])
    model = load_model(pth, config=cfg)
    assert model.predictor.variant == "real" and model.relation.window == 20
    assert model.config["predictor"]["sizes"]["width"] == 8
    # a run config naming another predictor is not used: the preset (release sizes) is
    with pytest.raises(InputError, match="weights do not match the network") as err:
        load_model(pth, config=compose_config([]))
    assert str(pth) in str(err.value)


def test_a_folder_that_is_not_a_bundle_is_refused_clearly(tmp_path, bundle):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert not is_bundle(empty) and is_bundle(bundle[1])
    assert is_bundle(bundle[1] / "weights.safetensors")
    with pytest.raises(InputError, match=r"is not a bundle: it has no config\.json and no "
                                         r"weights\.safetensors") as err:
        load_model(empty)
    assert str(err.value).startswith(f"{empty}: ")
    half = tmp_path / "half"
    half.mkdir()
    (half / "config.json").write_text("{}")
    assert not is_bundle(half) and not is_bundle(half / "config.json")
    with pytest.raises(InputError, match=r"it has no weights\.safetensors"):
        load_model(half / "config.json")
    with pytest.raises(InputError, match="is not a bundle"):
        app.run(tiny_cfg(f"checkpoint={empty}"), tmp_path / "eval")
    with pytest.raises(InputError, match="is a folder, not a weights file"):
        load_model("two_branch", weights=empty)


def test_weights_no_predictor_recognises_name_the_file(tmp_path):
    pth = tmp_path / "x.pth"
    torch.save({"w": torch.zeros(1)}, pth)
    with pytest.raises(InputError, match=r"weights no predictor recognises \(those that read "
                                         rf"released weights: {RELEASE}\); its keys: w") as err:
        load_model(str(pth))
    assert str(err.value).startswith(f"{pth}: ") and "config.json" not in str(err.value)
    # recognised (18 albedo channels: syn) but not the release's network: the keys are named
    small = tmp_path / "small_syn.pth"
    state = TwoBranchNet(sizes=SMALL).state_dict()
    state["extra.weight"] = torch.zeros(1)
    torch.save({"params": state}, small)
    with pytest.raises(InputError, match="weights do not match the network") as err:
        load_model(small)
    assert str(small) in str(err.value) and "unexpected keys: extra.weight" in str(err.value)
    with pytest.raises(InputError, match="is a weights file itself"):
        load_model(small, weights=small)


def test_unknown_specs_list_what_would_load(tmp_path):
    for spec in ("no_such_predictor", tmp_path / "missing" / "bundle"):
        with pytest.raises(InputError, match="checkpoint not found") as err:
            load_model(spec)
        assert "shipped models: default, predictor_only" in str(err.value)
        assert "predictors: " in str(err.value) and RELEASE in str(err.value)


def test_shipped_models_are_found_by_name(tmp_path, monkeypatch):
    import nfp.learn.model as m

    monkeypatch.setattr(m, "MODELS_DIR", tmp_path / "models")
    monkeypatch.setattr(m, "DEFAULT_MODEL", tmp_path / "models" / "default")
    small = load_model("two_branch")
    save_bundle(small, tmp_path / "models" / "predictor_only")
    assert m.checkpoint_path(None) == tmp_path / "models" / "default"
    assert m.checkpoint_path("predictor_only") == tmp_path / "models" / "predictor_only"
    loaded = load_model("predictor_only")
    assert torch.equal(net_weights(loaded), net_weights(small))
    with pytest.raises(InputError, match="none given and the default model is not installed"):
        load_model(None)
    # an existing relative path wins over a shipped name; other names stay paths
    monkeypatch.chdir(tmp_path)
    (tmp_path / "predictor_only").mkdir()
    assert m.checkpoint_path("predictor_only") == m.Path("predictor_only")
    assert m.checkpoint_path("elsewhere/bundle") == m.Path("elsewhere/bundle")
    assert m.shipped_models() == ["predictor_only"]


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_load_model_on_cuda_without_a_gpu_says_so():
    with pytest.raises(ConfigError, match="torch sees no CUDA device"):
        load_model("predictor_only", device="cuda")


@pytest.mark.parametrize("content, needle", [(b"", "is empty (0 bytes)"),
                                             (bytes(range(256)) * 8, "not a loadable torch"),
                                             (b"hello", "not a loadable torch")],
                         ids=["empty", "binary", "text"])
def test_damaged_weights_give_one_short_reason(tmp_path, content, needle):
    bad = tmp_path / "net_g.pth"
    bad.write_bytes(content)
    for args in ((RELEASE, bad), (bad, None)):
        with pytest.raises(InputError) as err:
            load_model(*args)
        msg = str(err.value)
        assert msg.startswith(f"{bad}: ") and needle in msg
        assert "\n" not in msg and "weights_only" not in msg and not msg.endswith(": ")


def test_a_blend_interpolates_the_weights_of_two_models_of_one_architecture(bundle):
    small = bundle[0]
    torch.manual_seed(2)
    other = load_model("two_branch")
    a, b = net_weights(small), net_weights(other)
    assert not torch.equal(a, b)
    for w in (0.0, 0.25, 1.0):
        mixed = net_weights(blend_models(small, other, w))
        torch.testing.assert_close(mixed, (1 - w) * a + w * b, atol=1e-7, rtol=0)
    half = blend_models(small, other, 0.5)
    assert half.config == small.config and half.relation.window == small.relation.window
    with pytest.raises(ConfigError, match=r"blend weight is in \[0, 1\], got 1.5"):
        blend_models(small, other, 1.5)
    with pytest.raises(ConfigError, match="differ in denoiser, predictor, model"):
        blend_models(small, load_model(RELEASE), 0.5)


def test_the_validation_script_writes_a_blend_as_a_bundle(bundle, tmp_path):
    from tests.benchmark_scripts import load_script

    small, folder = bundle
    torch.manual_seed(3)
    other = save_bundle(load_model("two_branch"), tmp_path / "other")
    load_script("validate_checkpoints").blend(str(folder), str(other), 0.3, tmp_path / "mix",
                                              "a test")
    mixed = load_model(tmp_path / "mix")
    expected = 0.7 * net_weights(small) + 0.3 * net_weights(load_model(other))
    torch.testing.assert_close(net_weights(mixed), expected, atol=1e-7, rtol=0)
    facts = json.loads((tmp_path / "mix" / "config.json").read_text())["training"]
    assert facts == {"stage": "blend", "blend": {"from": [str(folder), str(other)],
                                                 "weight": 0.3}, "selected": "a test"}


@pytest.mark.parametrize("override, needles", [
    ("data.val_size=abc", ("data.val_size=abc", "could not be converted to Integer")),
    ("nosuch.key=1", ("nosuch.key", "not in 'NfpConfig'")),
    ("relation=nosuch", ("relation/nosuch", "Available options in 'relation': exact")),
])
def test_an_override_hydra_cannot_apply_is_one_config_error_line(override, needles):
    with pytest.raises(ConfigError) as info:
        compose_config([override])
    message = str(info.value)
    assert "\n" not in message and "search path" not in message
    assert all(n in message for n in needles)
