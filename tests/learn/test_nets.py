"""Networks: shapes, sizes, a gradient step each, and strict loading of released weights
(``nfp.load_model`` itself: tests/test_loading.py)."""

from __future__ import annotations

import pytest
import torch

from nfp import registry
from nfp.errors import InputError
from nfp.learn.model import load_state_grown, load_state_strict, read_state_dict
from nfp.learn.nets.interfaces import PredictorInputs
from nfp.learn.nets.nafnet import NAFBlock, NAFUNet, TwoBranchNet
from nfp.learn.nets.profile import count_macs, count_parameters
from nfp.plugins import discover

discover()
SMALL = {"width": 8, "enc_blocks": [1, 1, 1, 1], "middle_blocks": 1, "dec_blocks": [1, 1, 1, 1]}


def inputs(b: int = 2, h: int = 24, w: int = 40, seed: int = 0, relation: str = "exact"
           ) -> PredictorInputs:
    g = torch.Generator().manual_seed(seed)
    near, far = torch.rand(b, 3, h, w, generator=g), torch.rand(b, 3, h, w, generator=g) * 0.1
    rel = registry.build("relation", {"name": relation})(near, far, 2.414, 10.0)
    return PredictorInputs(near, far, near, far, rel)


def test_unet_pads_any_size_and_crops_back():
    net = NAFUNet(5, 7, SMALL)
    for h, w in [(16, 16), (17, 33), (5, 3)]:
        assert net(torch.rand(1, 5, h, w)).shape == (1, 7, h, w)
    with pytest.raises(ValueError, match="expected 5 input channels"):
        net(torch.rand(1, 4, 16, 16))


def test_reference_network_size_and_macs():
    net = TwoBranchNet()  # the release: width 32, enc [2,2,4,8], middle 12, dec [2,2,2,2]
    assert count_parameters(net) == pytest.approx(64.1e6, rel=0.005)
    macs = count_macs(net, torch.zeros(1, 21, 256, 256))
    assert macs == pytest.approx(44e9, rel=0.02)


def test_reference_module_names():
    keys = set(TwoBranchNet().state_dict())
    for key in ["intro_albedo.weight", "intro_specular.weight", "albedoMap.0.weight",
                "specularMap.0.weight", "encoders_albedo.3.7.beta", "downs_specular.0.weight",
                "middle_blks_albedo.11.conv5.bias", "ups_specular.3.0.weight",
                "decoders_albedo.0.1.norm2.weight", "middle_blks_specular.0.sca.1.weight"]:
        assert key in keys, key
    assert "ups_albedo.0.0.bias" not in keys  # 1x1 up-convolutions have no bias
    net = TwoBranchNet()
    assert net.specularMap[0].in_channels == 64 and net.albedoMap[0].out_channels == 6
    assert net.ups_specular[0][0].in_channels == 1024  # two 512-channel bottlenecks


@pytest.mark.parametrize("name, params, channels", [
    ("two_branch", {"sizes": SMALL}, None),
    ("single_branch", {"sizes": SMALL}, None),
    ("single_image", {"sizes": SMALL}, None),
    ("nfplight_reference", {"variant": "syn", "sizes": SMALL}, 21),
    ("nfplight_reference", {"variant": "real", "sizes": SMALL}, 33),
])
def test_predictors_shape_range_and_gradient_step(name, params, channels):
    net = registry.build("predictor", {"name": name, **params})
    x = inputs(relation="reference" if name == "nfplight_reference" else "exact")
    if channels:
        assert net.features(x).shape[1] == channels
        assert net.features(x).abs().max() <= 1
    out = net(x)
    assert out.shape == (2, 10, 24, 40) and out.abs().max() <= 1
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    before = [p.detach().clone() for p in net.parameters()]
    loss = (out - torch.zeros_like(out)).abs().mean()
    loss.backward()
    opt.step()
    assert torch.isfinite(loss)
    assert any(not torch.equal(a, b) for a, b in zip(before, net.parameters(), strict=True))


def test_denoisers():
    x = inputs()
    nn_den = registry.build("denoiser", {"name": "nafnet", "sizes": SMALL})
    near, far = nn_den(x.near, x.far)
    assert near.shape == far.shape == (2, 3, 24, 40)
    # Zero-initialised residual blocks: an untrained residual denoiser starts near identity.
    assert (near - x.near).abs().mean() < 0.2
    loss = near.mean() + far.mean()
    loss.backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in nn_den.parameters())
    ident = registry.build("denoiser", {"name": "none"})
    assert ident(x.near, x.far)[0] is x.near


@pytest.mark.parametrize("wrap", ["raw", "params", "state_dict", "module", "orig_mod"])
def test_released_checkpoint_forms_load_strictly(wrap, tmp_path):
    src = TwoBranchNet(sizes=SMALL)
    state = src.state_dict()
    if wrap in ("module", "orig_mod"):
        prefix = "module." if wrap == "module" else "_orig_mod."
        state = {prefix + k: v for k, v in state.items()}
        state["step_counter"] = torch.tensor(3)
    blob = {"raw": state, "params": {"params": state}, "state_dict": {"state_dict": state},
            "module": {"params": state}, "orig_mod": state}[wrap]
    path = tmp_path / "net.pth"
    torch.save(blob, path)
    dst = TwoBranchNet(sizes=SMALL)
    load_state_strict(dst, read_state_dict(path), path)
    for (k, a), b in zip(src.state_dict().items(), dst.state_dict().values(), strict=True):
        assert torch.equal(a, b), k


def test_loader_reports_mismatches_clearly(tmp_path):
    path = tmp_path / "net.pth"
    state = TwoBranchNet(sizes=SMALL).state_dict()
    state.pop("intro_albedo.weight")
    state["extra.weight"] = torch.zeros(1)
    torch.save({"params": state}, path)
    with pytest.raises(InputError, match=r"missing keys: intro_albedo.weight; unexpected keys: "
                                         r"extra.weight") as info:
        load_state_strict(TwoBranchNet(sizes=SMALL), read_state_dict(path), path)
    assert str(path) in str(info.value)
    with pytest.raises(InputError, match="weights file not found"):
        read_state_dict(tmp_path / "absent.pth")
    (tmp_path / "junk.pth").write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="not a loadable torch checkpoint"):
        read_state_dict(tmp_path / "junk.pth")


def test_layer_norm_2d_matches_the_per_pixel_channel_statistics():
    from nfp.learn.nets.nafnet import LayerNorm2d

    norm = LayerNorm2d(6)
    with torch.no_grad():
        norm.weight.uniform_(0.5, 2)
        norm.bias.uniform_(-1, 1)
    x = torch.randn(2, 6, 7, 9) * 3 + 1
    mu, var = x.mean(1, keepdim=True), x.var(1, keepdim=True, unbiased=False)
    want = (x - mu) / (var + norm.eps).sqrt() * norm.weight.view(1, -1, 1, 1) \
        + norm.bias.view(1, -1, 1, 1)
    got = norm(x)
    assert got.is_contiguous() and torch.allclose(got, want, atol=1e-5)
    # inference runs channels-last: the format is kept (an NCHW copy made it 1.7x slower)
    got = norm(x.contiguous(memory_format=torch.channels_last))
    assert got.is_contiguous(memory_format=torch.channels_last)
    assert torch.allclose(got, want, atol=1e-5)


GROWN = {"width": 8, "enc_blocks": [1, 1, 2, 3], "middle_blocks": 3, "dec_blocks": [2, 1, 1, 1]}


def randomised(net: torch.nn.Module, seed: int) -> torch.nn.Module:
    """Every parameter random, residual scales included (a trained network's are not 0)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in net.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 0.3)
    return net


@pytest.mark.parametrize("make", [lambda sizes: TwoBranchNet(sizes=sizes),
                                  lambda sizes: NAFUNet(6, 6, sizes)], ids=["two_branch", "unet"])
def test_a_grown_network_computes_what_its_source_did_and_its_new_blocks_train(make):
    src, dst = randomised(make(SMALL), 1), randomised(make(GROWN), 2)
    names = load_state_grown(dst, src.state_dict(), "src.pth")
    branches = 2 if isinstance(src, TwoBranchNet) else 1
    added = branches * (1 + 2 + 2 + 1)  # enc level 2 +1, level 3 +2, middle +2, dec 0 +1
    assert sum(n.endswith(".beta") for n in names) == added
    assert sum(isinstance(m, NAFBlock) for m in dst.modules()) \
        == sum(isinstance(m, NAFBlock) for m in src.modules()) + added
    x = torch.rand(2, src.in_albedo + src.in_specular if branches == 2 else 6, 32, 48)
    torch.testing.assert_close(dst(x), src(x), rtol=0, atol=1e-6)
    dst(x).square().mean().backward()
    new = dict(dst.named_parameters())
    assert all(new[n].grad is not None for n in names)
    assert any(new[n].grad.abs().sum() > 0 for n in names if n.endswith((".beta", ".gamma")))


def test_growth_refuses_weights_that_are_not_a_smaller_version_of_the_network():
    state = TwoBranchNet(sizes=GROWN).state_dict()
    with pytest.raises(InputError, match=r"big.pth.*unexpected keys: decoders_albedo\.0\.1\."):
        load_state_grown(TwoBranchNet(sizes=SMALL), state, "big.pth")
    with pytest.raises(InputError, match=r"wide.pth.*wrong shape"):
        load_state_grown(TwoBranchNet(sizes={**GROWN, "width": 16}), state, "wide.pth")
    with pytest.raises(InputError, match=r"unet.pth.*shares no NAFBlock"):
        load_state_grown(TwoBranchNet(sizes=GROWN), NAFUNet(6, 6, SMALL).state_dict(), "unet.pth")
