"""Data pipeline: augmentation physics, determinism, workers, resume order, input modes."""

from __future__ import annotations

import pytest
import torch
from torch.utils.data import DataLoader

from nfp import registry
from nfp.app.loading import compose_config
from nfp.errors import ConfigError
from nfp.learn.data import (
    FolderSource,
    MaterialDataset,
    OffsetSampler,
    ProceduralSource,
    SampleSpec,
    check_val_apart,
    dataset,
    flip_x,
    flip_y,
    quantize,
    rot90,
    split_files,
)
from nfp.physics.render import capture, colocated, render
from nfp.physics.svbrdf import SVBRDF
from nfp.plugins import discover

discover()
SPEC = SampleSpec(near=2.414, far=10.0, lamp_intensity=16.0, gamma=2.2)


def procedural(index: int = 0, res: int = 33):
    return registry.build("material", {"name": "procedural", "seed": 4})(index, res)


@pytest.mark.parametrize("op, image_op", [
    (flip_x, lambda t: t.flip(-1)),
    (flip_y, lambda t: t.flip(-2)),
    (lambda m: rot90(m, 1), lambda t: t.rot90(1, dims=(-2, -1))),
    (lambda m: rot90(m, 3), lambda t: t.rot90(3, dims=(-2, -1))),
])
def test_augmentations_commute_with_rendering(op, image_op):
    """Transforming the maps (normals included) == transforming the photo of the sample
    under the centred flash, which every symmetry of the square leaves in place."""
    m = procedural()
    torch.testing.assert_close(capture(op(m), 2.414), image_op(capture(m, 2.414)),
                               rtol=1e-4, atol=1e-5)


def test_rot90_moves_an_offset_light_with_the_sample():
    m = procedural(2)
    light = torch.tensor([0.7, 0.2, 2.5])
    # CCW quarter turn of the sample (y up) maps the point (x, y) to (-y, x).
    turned = torch.tensor([-0.2, 0.7, 2.5])
    torch.testing.assert_close(render(rot90(m, 1), turned, turned),
                               render(m, light, light).rot90(1, dims=(-2, -1)),
                               rtol=1e-4, atol=1e-5)


def test_dataset_is_a_pure_function_of_the_index():
    noise = registry.build("noise", {"name": "handheld"})
    ds = MaterialDataset([(ProceduralSource({"name": "procedural", "seed": 0}), 1.0)], SPEC,
                         noise, 32, seed=3, length=8)
    a, b, c = ds[5], ds[5], ds[6]
    for key in ("maps", "near", "far", "noisy_near", "noisy_far"):
        assert torch.equal(a[key], b[key]), key
    assert not torch.equal(a["noisy_far"], c["noisy_far"])
    assert a["near"].shape == (3, 32, 32) and a["maps"].shape == (10, 32, 32)
    assert a["near"].max() <= 1 and a["near"].min() >= 0


def test_samples_say_where_their_shots_were_taken_from():
    """Hand-held samples carry the offset positions their noisy captures were rendered
    from; the clean ones among them the ideal positions."""
    noise = registry.build("noise", {"name": "handheld"})
    ds = MaterialDataset([(ProceduralSource({"name": "procedural", "seed": 0}), 1.0)], SPEC,
                         noise, 16, seed=0, length=12, clean_fraction=0.5)
    ideal = torch.tensor(SPEC.positions())
    samples = [ds[i] for i in range(12)]
    clean = [s for s in samples if s["clean"]]
    noisy = [s for s in samples if not s["clean"]]
    assert clean and noisy
    for s in clean:
        assert torch.equal(s["noisy_positions"], ideal)
    for s in noisy:
        assert s["noisy_positions"].shape == (2, 3)
        assert (s["noisy_positions"] - ideal).abs().max() > 1e-3


def test_clean_captures_can_keep_a_hand_held_far_height():
    """With data.clean_far_std the clean samples' far shot is from a drawn height: its
    capture is the far render from there, about (h_F / z)^2 as bright as the ideal one."""
    class Rough:  # a rough constant material: the far photo's brightness is all that moves
        def describe(self, index: int) -> str:
            return "rough"

        def get(self, index, resolution, gen, window) -> SVBRDF:
            return SVBRDF.constant(d=0.5, r=0.8, s=0.04, size=resolution)

    noise = registry.build("noise", {"name": "handheld"})
    src = [(Rough(), 1.0)]
    plain = MaterialDataset(src, SPEC, noise, 16, seed=0, length=12, clean_fraction=1.0)
    moved = MaterialDataset(src, SPEC, noise, 16, seed=0, length=12, clean_fraction=1.0,
                            clean_far_std=1.0)
    heights = []
    for i in range(12):
        a, b = plain[i], moved[i]
        assert torch.equal(a["noisy_near"], b["noisy_near"]) and a["clean"] and not b["clean"]
        z = float(b["noisy_positions"][1, 2])
        heights.append(z)
        ratio = b["noisy_far"].mean() / a["noisy_far"].mean()
        assert float(ratio) == pytest.approx((10.0 / z) ** 2, rel=0.03)
    assert max(abs(z - 10.0) for z in heights) > 0.3
    with pytest.raises(ConfigError, match="clean_far_std"):
        MaterialDataset(src, SPEC, noise, 16, seed=0, length=2, clean_far_std=-1.0)


def test_workers_do_not_duplicate_samples():
    noise = registry.build("noise", {"name": "handheld"})
    ds = MaterialDataset([(ProceduralSource({"name": "procedural", "seed": 0}), 1.0)], SPEC,
                         noise, 16, seed=0, length=8)
    serial = [b["noisy_far"] for b in DataLoader(ds, batch_size=2)]
    parallel = [b["noisy_far"] for b in DataLoader(ds, batch_size=2, num_workers=2)]
    for s, p in zip(serial, parallel, strict=True):
        assert torch.equal(s, p)
    flat = torch.cat(serial).flatten(1)
    assert len({tuple(row[:16].tolist()) for row in flat}) == 8


def test_offset_sampler_resumes_in_order():
    # the run's whole length: a resumed epoch counts its done batches (test_training)
    assert list(OffsetSampler(10, 4)) == [4, 5, 6, 7, 8, 9] and len(OffsetSampler(10, 4)) == 10


def test_input_modes():
    assert SampleSpec(2.414, 10.0, 16, 2.2).positions() == ((0, 0, 2.414), (0.0, 0, 10.0))
    assert SampleSpec(2.414, 10.0, 16, 2.2, inputs="near_near").positions()[1] == (0.5, 0, 2.414)
    assert SampleSpec(2.414, 10.0, 16, 2.2, inputs="far_far").positions()[0] == (0, 0, 10.0)
    with pytest.raises(ConfigError, match="near_far, near_near, far_far"):
        SampleSpec(2.414, 10.0, 16, 2.2, inputs="both").positions()


def test_quantize_is_an_8bit_camera():
    # Closed-form codes: 0.5 ** (1 / 2.2) * 255 = 186.08 -> 186; 0.001 -> 11.05 -> 11.
    x = torch.tensor([0.0, 0.001, 0.5, 1.0, 1.5])
    want = torch.tensor([0.0, (11 / 255) ** 2.2, (186 / 255) ** 2.2, 1.0, 1.0])
    torch.testing.assert_close(quantize(x, 2.2, 8), want)
    dense = quantize(torch.linspace(0, 1, 100_000), 2.2, 8)
    codes = torch.round(dense.double() ** (1 / 2.2) * 255)
    assert torch.equal(torch.unique(codes), torch.arange(256.0, dtype=torch.float64))
    # every value is one of the 256 levels (up to float32 rounding of the power)
    torch.testing.assert_close(dense.double(), (codes / 255) ** 2.2, rtol=1e-6, atol=1e-7)
    assert torch.equal(quantize(x, 2.2, 0), x.clamp(0, 1))


def test_folder_source_crops(deschaintre_files):
    src = FolderSource(deschaintre_files[0].parent)
    assert len(src) == len(deschaintre_files)
    gen = torch.Generator().manual_seed(0)
    crop = src.get(0, 256, gen)
    centre = src.get(0, 256, None)
    assert crop.shape == centre.shape == (1, 256, 256)
    crop.validate("crop")


def test_folder_split_is_disjoint_and_complete(tmp_path):
    files = [tmp_path / f"m{i:02d}.png" for i in range(10)]
    train, test = split_files(files, "train", 4), split_files(files, "test", 4)
    assert [f.name for f in test] == ["m03.png", "m07.png"]
    assert sorted(train + test) == files and not set(train) & set(test)
    assert split_files(files, "all", 4) == files
    fit, val = split_files(files, "fit", 4), split_files(files, "val", 4)
    assert [f.name for f in val] == ["m04.png", "m09.png"]  # 4th, 8th of m00-02 04-06 08 09
    assert sorted(fit + val) == train and not set(fit) & set(val)
    with pytest.raises(ConfigError, match="part must be one of"):
        split_files(files, "valid", 4)
    with pytest.raises(ConfigError, match="test_every must be >= 2"):
        split_files(files, "train", 1)


def test_an_endless_source_needs_a_set_size(tmp_path):
    """``test_size: null`` means every file of a folder; a procedural test source has no
    end, so it is refused in one line instead of a TypeError."""
    procedural_test = [f"data.root={tmp_path}", "data=deschaintre_split",
                       "data.eval_sources=[{kind: material, name: procedural, seed: 9}]"]
    cfg = compose_config(procedural_test)
    assert cfg.data.test_size is None
    with pytest.raises(ConfigError, match=r"data.test_size is null.*endless.*test_size=N"):
        dataset(cfg, "test", 32)
    assert len(dataset(compose_config([*procedural_test, "data.test_size=3"]), "test", 32)) == 3


def test_validation_materials_are_never_test_materials(tmp_path):
    """Checkpoints are chosen on validation: the shipped configs keep it apart from the
    test set, and a config that validates on the test materials is refused."""
    cfg = compose_config(["data.val_size=2", "data.test_size=2"])
    val, test = dataset(cfg, "val", 32), dataset(cfg, "test", 32)
    assert not torch.equal(val[0]["maps"], test[0]["maps"][:, :32, :32])
    same = "[{kind: material, name: procedural, seed: 7919, kinds: null, weight: 2.0}]"
    for overrides in ([f"data.val_sources={same}"],
                      [f"data.root={tmp_path}", "data=deschaintre_split",
                       f"data.val_sources=[{{kind: folder, root: {tmp_path}}}]"]):
        with pytest.raises(ConfigError, match="val_sources repeats a test source"):
            dataset(compose_config(overrides), "val", 32)
    ok = compose_config([f"data.root={tmp_path}", "data=deschaintre_split",
                         f"data.val_sources=[{{kind: folder, root: {tmp_path}, part: train}}]"])
    check_val_apart(list(ok.data.val_sources), list(ok.data.eval_sources))  # disjoint parts
    folder = {"kind": "folder", "root": str(tmp_path)}
    check_val_apart([{**folder, "part": "val"}], [{**folder, "part": "fit"}])
    for val_part, test_part in (("val", "train"), ("fit", "all"), ("train", "fit")):
        with pytest.raises(ConfigError, match="val_sources repeats a test source"):
            check_val_apart([{**folder, "part": val_part}], [{**folder, "part": test_part}])


def test_training_crops_are_windows_of_whole_samples():
    """A 16-px crop of a 48-px sample is the material generated at 48 px, cropped, and
    rendered with the geometry of its window; validation takes the central window and
    test-style sets (sample_size 0) whole samples."""
    src = ProceduralSource({"name": "procedural", "seed": 0})
    noise = registry.build("noise", {"name": "none"})
    train = MaterialDataset([(src, 1.0)], SPEC, noise, 16, seed=1, length=4, sample_size=48)
    s = train[2]
    top, left, full_h, full_w = s["crop"].tolist()
    assert (full_h, full_w) == (48, 48) and 0 <= top <= 32 and 0 <= left <= 32
    crop = s["crop"][None]
    torch.testing.assert_close(s["noisy_far"], s["far"], atol=1e-6, rtol=0)
    m = SVBRDF.from_network(s["maps"][None])
    torch.testing.assert_close(s["near"], quantize(capture_window(m, 2.414, crop), 2.2, 8)[0])
    val = MaterialDataset([(src, 1.0)], SPEC, noise, 16, seed=1, length=2, fixed=True,
                          sample_size=48)
    assert val[0]["crop"].tolist() == [16, 16, 48, 48]
    torch.testing.assert_close(SVBRDF.from_network(val[0]["maps"][None]).d,
                               src.get(0, 48, None).crop(16, 16, 16).d)
    whole = MaterialDataset([(src, 1.0)], SPEC, noise, 16, seed=1, length=2, fixed=True)
    assert whole[0]["crop"].tolist() == [0, 0, 16, 16]
    with pytest.raises(ConfigError, match="sample_size=8 is smaller"):
        MaterialDataset([(src, 1.0)], SPEC, noise, 16, seed=1, length=2, sample_size=8)


def capture_window(m, h: float, crop: torch.Tensor) -> torch.Tensor:
    return colocated(m, (0.0, 0.0, h), 16.0, crop)
