"""``nfp.evaluation.clean_inputs``: the constancy and denoiser-change measurements."""

from __future__ import annotations

import pytest
import torch
from torch import Tensor, nn

from nfp.app.loading import compose_config
from nfp.evaluation.clean_inputs import (
    CONSTANCY_RMSE,
    CONSTANTS,
    constancy,
    denoiser_change,
    deviation,
)
from nfp.learn.model import MaterialModel, build_model
from nfp.learn.nets.interfaces import Denoiser, Predictor, PredictorInputs


class ConstantPredictor(Predictor):
    """Network-space maps ``value`` ``(10,)`` everywhere, whatever the captures."""

    def __init__(self, value: Tensor) -> None:
        super().__init__()
        self.value = nn.Parameter(value, requires_grad=False)

    def forward(self, inputs: PredictorInputs) -> Tensor:
        b, _, h, w = inputs.near.shape
        return self.value.view(1, -1, 1, 1).expand(b, -1, h, w).clone()


class Brightening(Denoiser):
    def forward(self, near: Tensor, far: Tensor) -> tuple[Tensor, Tensor]:
        return 1.25 * near, 1.1 * far


@pytest.fixture
def model() -> MaterialModel:
    torch.manual_seed(0)
    return build_model(compose_config(["denoiser=none"]))


def test_deviation_is_zero_for_a_constant_map_and_local_to_a_bump():
    t = torch.full((1, 3, 16, 16), 0.4)
    assert float(deviation(t).max()) < 1e-7
    t[..., 4:6, 4:6] += 0.3
    dev = deviation(t)
    assert float(dev[4:6, 4:6].min()) > 10 * float(dev[10:, 10:].max()) > 0


def test_a_model_that_returns_constant_maps_passes_and_a_random_one_does_not(model):
    # the network's own maps: infer.fill=uniform would give each the constant it fits
    random = [constancy(model, *c, size=64, fill="clipped") for c in CONSTANTS]
    assert all(0 < r.disc_px < 64 * 64 for r in random)
    assert not any(r.passed for r in random)
    assert max(random[0].inside.values()) > CONSTANCY_RMSE
    value = torch.tensor([0.0, 0.0, 1.0, -0.4, -0.4, -0.4, -0.4, -0.9, -0.9, -0.9])
    model.predictor = ConstantPredictor(value)
    flat = constancy(model, *CONSTANTS[1], size=64, fill="clipped")
    assert flat.passed and max(*flat.inside.values(), *flat.outside.values()) < 1e-6
    assert flat.estimate.svbrdf.d.mean() == pytest.approx(0.3)


def test_constancy_refuses_a_material_whose_near_capture_does_not_clip(model):
    with pytest.raises(ValueError, match="does not saturate"):
        constancy(model, 0.05, 0.9, 0.01, size=32)


def test_denoiser_change_is_zero_without_a_denoiser_and_reads_a_gain(model):
    near, far = torch.rand(1, 3, 16, 16) * 0.5 + 0.1, torch.rand(1, 3, 16, 16) * 0.5 + 0.1
    assert denoiser_change(model, near, far) == (0.0, 0.0)
    model.denoiser = Brightening()
    assert denoiser_change(model, near, far) == pytest.approx((0.25, 0.1))


def test_the_benchmark_picture_holds_eight_panels_per_material(model):
    from tests.benchmark_scripts import load_script

    row = load_script("clean_inputs").picture_row(constancy(model, *CONSTANTS[1], size=32))
    assert row.shape == (3, 32, 8 * 32)
    assert float(row.min()) >= 0 and float(row.max()) <= 1


def test_the_benchmark_averages_the_symmetries_it_is_given(model, monkeypatch, tmp_path):
    import json
    import sys

    from tests.benchmark_scripts import load_script

    script, seen = load_script("clean_inputs"), []

    def small_constancy(m: MaterialModel, d: float, r: float, s: float, symmetries: int,
                        fill: str):
        seen.append((symmetries, fill))
        return constancy(m, d, r, s, size=32, symmetries=symmetries, fill=fill)

    monkeypatch.setattr(script, "load_model", lambda name: model)
    monkeypatch.setattr(script, "constancy", small_constancy)
    out = tmp_path / "c.json"
    monkeypatch.setattr(sys, "argv", ["clean_inputs.py", "--symmetries", "4", "--count", "1",
                                      "--fill", "clipped", "--json", str(out)])
    script.main()
    assert seen == [(4, "clipped")] * len(CONSTANTS)
    saved = json.loads(out.read_text())
    assert saved["symmetries"] == 4 and saved["fill"] == "clipped"
