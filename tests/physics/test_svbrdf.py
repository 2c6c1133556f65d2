"""The SVBRDF container: network space, validation, crops."""

from __future__ import annotations

import pytest
import torch

from nfp.errors import InputError
from nfp.physics.svbrdf import SVBRDF, normalize


def random_svbrdf(b: int = 2, size: int = 8, seed: int = 0) -> SVBRDF:
    g = torch.Generator().manual_seed(seed)
    n = normalize(torch.randn(b, 3, size, size, generator=g)
                  + torch.tensor([0, 0, 2.0]).view(1, 3, 1, 1))
    d, r, s = (torch.rand(b, c, size, size, generator=g) for c in (3, 1, 3))
    return SVBRDF(n, d, r, s)


def test_network_space_round_trip():
    m = random_svbrdf()
    t = m.to_network()
    assert t.shape == (2, 10, 8, 8) and t.min() >= -1 and t.max() <= 1
    back = SVBRDF.from_network(t)
    for a, b in zip(m.maps().values(), back.maps().values(), strict=True):
        torch.testing.assert_close(a, b)
    # Channel order n d r s.
    torch.testing.assert_close(t[:, 6:7], m.r * 2 - 1)


def test_from_network_renormalises_and_clamps():
    t = torch.zeros(1, 10, 4, 4)
    t[:, 2] = 0.5  # short normal
    t[:, 3:] = 1.5  # out of range
    m = SVBRDF.from_network(t)
    torch.testing.assert_close(m.n.norm(dim=1), torch.ones(1, 4, 4))
    assert m.d.max() == 1 and m.s.max() == 1
    with pytest.raises(ValueError, match=r"\(B, 10, H, W\)"):
        SVBRDF.from_network(torch.zeros(1, 9, 4, 4))


def test_from_network_inplace_matches_and_reuses_the_tensor():
    t = torch.randn(2, 10, 6, 6, generator=torch.Generator().manual_seed(1)) * 1.5
    copy = SVBRDF.from_network(t.clone())
    m = SVBRDF.from_network(t, inplace=True)
    for k in "ndrs":
        torch.testing.assert_close(getattr(m, k), getattr(copy, k))
    assert m.d.data_ptr() == t[:, 3:6].data_ptr()


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda m: setattr(m, "r", m.r.expand(-1, 3, -1, -1)), "roughness map has shape"),
        (lambda m: m.d.__setitem__((0, 0, 0, 0), float("nan")), "non-finite"),
        (lambda m: m.s.__setitem__((0, 0, 0, 0), 1.5), "specular values span"),
        (lambda m: setattr(m, "n", m.n * 2), "not unit length"),
        (lambda m: setattr(m, "d", m.d[:, :, :4]), "diffuse map has shape"),
    ],
)
def test_validate_names_the_problem(mutate, message):
    m = random_svbrdf()
    m.validate("mat.png")
    mutate(m)
    with pytest.raises(InputError, match=message) as info:
        m.validate("mat.png")
    assert str(info.value).startswith("mat.png: ")


def test_crop_index_cat_resize():
    m = random_svbrdf(b=3, size=16)
    c = m.center_crop(8)
    assert c.shape == (3, 8, 8)
    torch.testing.assert_close(c.d, m.d[:, :, 4:12, 4:12])
    assert m[1].shape == (1, 16, 16) and SVBRDF.cat([m[0], m[2]]).shape == (2, 16, 16)
    assert m.resize(32).shape == (3, 32, 32) and m.resize(4).shape == (3, 4, 4)
    m.resize(32).validate("resized")
    with pytest.raises(InputError, match="cannot crop"):
        m.center_crop(32)


def test_constant_material():
    m = SVBRDF.constant((0.1, 0.2, 0.3), 0.5, 0.04, 4, batch=2, dtype=torch.float64)
    m.validate()
    assert m.d[1, :, 2, 2].tolist() == pytest.approx([0.1, 0.2, 0.3])
    assert m.n[0, :, 0, 0].tolist() == [0, 0, 1] and m.dtype == torch.float64


def test_normalize_gives_unit_vectors_keeps_zeros_finite_and_has_exact_gradients():
    v = torch.randn(2, 3, 5, 5, dtype=torch.float64)
    v[0, :, 0, 0] = 0
    u = normalize(v)
    assert torch.all(u[0, :, 0, 0] == 0)
    length = u.pow(2).sum(1).sqrt()
    length[0, 0, 0] = 1
    assert torch.allclose(length, torch.ones_like(length), atol=1e-12)
    assert torch.allclose(u, v / v.norm(dim=1, keepdim=True).clamp_min(1e-12))
    w = torch.randn(1, 3, 3, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(normalize, (w,))
