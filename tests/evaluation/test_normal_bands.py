"""``benchmarks/normal_bands.py``: the band split and its gains on known estimates."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from tests.benchmark_scripts import load_script


def normals(xy: torch.Tensor) -> torch.Tensor:
    return F.normalize(torch.cat([xy, torch.ones_like(xy[:, :1])], 1), dim=1)


def test_gains_read_a_flattened_estimate_as_too_flat_and_the_truth_as_right():
    nb = load_script("normal_bands")
    g = torch.Generator().manual_seed(0)
    broad = F.interpolate(torch.randn(1, 2, 4, 4, generator=g), size=64, mode="bicubic")
    xy = 0.3 * broad + 0.05 * torch.randn(1, 2, 64, 64, generator=g)
    true = normals(xy)
    same = nb.measure(true, true, 4.0)
    assert same["error"] == pytest.approx(0, abs=1e-7)
    assert same["broad_gain"] == pytest.approx(1) and same["fine_gain"] == pytest.approx(1)
    assert same["broad_relief"] > 3 * same["fine_relief"]
    half = 0.5 * true[:, :2]  # x, y halved exactly, z what keeps them unit vectors
    flat = nb.measure(true, torch.cat([half, (1 - half.pow(2).sum(1, keepdim=True)).sqrt()],
                                      1), 4.0)
    assert flat["broad_gain"] == pytest.approx(2, rel=1e-4)
    assert flat["fine_gain"] == pytest.approx(2, rel=1e-4)
    noisy = nb.measure(true, normals(xy + 0.2 * torch.randn(1, 2, 64, 64, generator=g)), 4.0)
    assert noisy["fine_gain"] < 0.5 < 0.9 < noisy["broad_gain"]  # invented fine relief
