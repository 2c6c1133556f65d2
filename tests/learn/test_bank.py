"""The material bank: generated once, reused, rebuilt when its inputs change."""

from __future__ import annotations

import logging

import torch

from nfp import registry
from nfp.learn.bank import MaterialBank
from nfp.plugins import discover

discover()
SPEC = {"name": "procedural", "seed": 3}


def test_bank_holds_the_sources_materials_and_is_reused(tmp_path):
    bank = MaterialBank(SPEC, 32, 3, workers=0, folder=tmp_path)
    direct = registry.build("material", SPEC)
    for i in range(3):
        want = direct(i, 32).to_network()
        got = bank.get(i).to_network()
        torch.testing.assert_close(got, want, atol=2e-3, rtol=0)  # float16 storage
    crop = bank.get(4, 8, 4, 16)  # index 4 is material 1 (mod 3), a window of it
    torch.testing.assert_close(crop.d, bank.get(1).d[..., 8:24, 4:20])
    stamp = bank.path.stat().st_mtime_ns
    assert MaterialBank(SPEC, 32, 3, workers=0, folder=tmp_path).path.stat().st_mtime_ns \
        == stamp  # loaded, not rebuilt
    other = MaterialBank({**SPEC, "seed": 4}, 32, 3, workers=0, folder=tmp_path)
    assert other.path != bank.path and len(list(tmp_path.glob("*.npy"))) == 2
    assert not list(tmp_path.glob(".*tmp*"))  # no half-written files left


def test_building_a_bank_names_the_earlier_ones(tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="nfp.learn.bank"):
        MaterialBank(SPEC, 16, 2, workers=0, folder=tmp_path)
        assert "other material bank" not in caplog.text  # the first bank: nothing to name
        first = next(tmp_path.glob("*.npy")).name
        MaterialBank({**SPEC, "seed": 5}, 16, 2, workers=0, folder=tmp_path)
    assert f"1 other material bank(s) in {tmp_path}" in caplog.text and first in caplog.text


def test_banked_training_samples_are_crops_of_the_bank(tmp_path, monkeypatch):
    from nfp.app.loading import compose_config
    from nfp.learn.data import dataset

    monkeypatch.setenv("NFP_CACHE", str(tmp_path))
    cfg = compose_config(["data.bank=2", "data.bank_workers=0", "data.sample_size=32",
                          "data.resolution=16"])
    ds = dataset(cfg, "train", 16, length=4)
    assert list((tmp_path / "banks").glob("procedural-32px-2-*.npy"))
    assert ds[0]["maps"].shape == (10, 16, 16)
    source = ds.sources[0][0]
    assert source.describe(5) == source.describe(3) == "procedural (seed 0) #1 (bank)"
