"""Image and SVBRDF-map I/O: round trips, the five-panel loader, error messages."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import OpenEXR
import pytest
import torch

from nfp.errors import InputError
from nfp.io import (
    PANEL_NAMES,
    atomic_write,
    load_deschaintre,
    load_deschaintre_panels,
    load_maps_folder,
    load_material,
    read_image,
    save_maps_folder,
    write_exr,
    write_png,
)
from nfp.physics.svbrdf import SVBRDF, normalize

EPS = 1e-6  # float32 slack on top of the quantisation bound


def random_image(h: int, w: int, c: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).random((h, w, c), dtype=np.float32)


def random_svbrdf(size: int = 16, seed: int = 0) -> SVBRDF:
    g = torch.Generator().manual_seed(seed)
    n = torch.rand(1, 3, size, size, generator=g) * 2 - 1
    n[:, 2] = n[:, 2].abs() + 0.1
    d, r, s = (torch.rand(1, c, size, size, generator=g) for c in (3, 1, 3))
    return SVBRDF(normalize(n), d, r, s)


def five_panel_image(size: int, panels: int = 5) -> np.ndarray:
    """A synthetic Deschaintre file ``(size, panels * size, 3)``: flat normals, graded maps."""
    ramp = np.linspace(0, 1, size, dtype=np.float32)[None, :, None]
    rendering = np.full((size, size, 3), 0.3, np.float32)
    normal = np.broadcast_to(np.array([0.5, 0.5, 1.0], np.float32), (size, size, 3))
    diffuse = np.broadcast_to(ramp * np.array([1.0, 0.5, 0.25], np.float32), (size, size, 3))
    rough = np.broadcast_to(np.array([0.2, 0.4, 0.6], np.float32), (size, size, 3))
    specular = np.broadcast_to(ramp[:, ::-1] * 0.5, (size, size, 3))
    return np.concatenate([rendering, normal, diffuse, rough, specular][:panels], axis=1)


def assert_input_error(exc: pytest.ExceptionInfo[InputError], path: Path, problem: str) -> None:
    assert exc.value.path == path
    assert str(path) in str(exc.value)
    assert problem in exc.value.problem


# ---- image round trips -------------------------------------------------------------
@pytest.mark.parametrize("channels", [1, 3, 4])
def test_exr_round_trip_is_exact(tmp_path: Path, channels: int) -> None:
    img = random_image(7, 9, channels) * 10 - 3  # floats outside [0, 1] survive
    path = write_exr(tmp_path / "a.exr", img)
    back = read_image(path)
    assert back.dtype == np.float32 and back.shape == (7, 9, channels)
    np.testing.assert_array_equal(back, img)
    names = set(OpenEXR.File(str(path), separate_channels=True).channels())
    assert names == {1: {"Y"}, 3: {"R", "G", "B"}, 4: {"R", "G", "B", "A"}}[channels]


def test_exr_half_and_arbitrary_single_channel(tmp_path: Path) -> None:
    z = random_image(5, 6, 1)[:, :, 0].astype(np.float16)
    path = tmp_path / "depth.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION}, {"Z": z}).write(str(path))
    back = read_image(path)
    assert back.dtype == np.float32
    np.testing.assert_array_equal(back[:, :, 0], z.astype(np.float32))


@pytest.mark.parametrize(("bits", "channels"), [(16, 3), (16, 1), (8, 3), (8, 4)])
def test_png_round_trip_within_half_step(tmp_path: Path, bits: int, channels: int) -> None:
    img = random_image(11, 13, channels)
    back = read_image(write_png(tmp_path / "a.png", img, bits=bits))
    assert back.dtype == np.float32 and back.shape == img.shape
    assert np.abs(back - img).max() <= 0.5 / (2**bits - 1) + EPS
    assert cv2.imread(str(tmp_path / "a.png"), cv2.IMREAD_UNCHANGED).dtype == (
        np.uint16 if bits == 16 else np.uint8)


def test_png_is_rgb_and_clipped(tmp_path: Path) -> None:
    img = np.zeros((2, 2, 3), np.float32)
    img[..., 0] = 2.0  # red, beyond 1: clipped
    img[..., 2] = -1.0  # blue, below 0: clipped
    path = write_png(tmp_path / "red.png", img, bits=8)
    assert (cv2.imread(str(path))[..., 2] == 255).all()  # cv2 stores BGR
    np.testing.assert_array_equal(read_image(path)[0, 0], [1, 0, 0])


def test_tensor_inputs_are_channel_first(tmp_path: Path) -> None:
    img = random_image(4, 5, 3)
    chw = torch.from_numpy(img).permute(2, 0, 1)
    for t in (chw, chw[None]):
        np.testing.assert_array_equal(read_image(write_exr(tmp_path / "t.exr", t)), img)


# ---- map folders -------------------------------------------------------------------
@pytest.mark.parametrize(("fmt", "atol"), [("png", 1e-4), ("exr", 1e-6)])
def test_maps_folder_round_trip(tmp_path: Path, fmt: str, atol: float) -> None:
    svbrdf = random_svbrdf()
    written = save_maps_folder(svbrdf, tmp_path / "mat", formats=(fmt,))
    assert [p.name for p in written] == [f"{m}.{fmt}" for m in svbrdf.maps()]
    back = load_maps_folder(tmp_path / "mat")
    for name, t in back.maps().items():
        assert t.dtype == torch.float32
        torch.testing.assert_close(t, svbrdf.maps()[name], atol=atol, rtol=0)
    torch.testing.assert_close(load_material(tmp_path / "mat").n, back.n)


def test_maps_folder_grayscale_albedo_and_rgb_roughness(tmp_path: Path) -> None:
    save_maps_folder(SVBRDF.constant(0.5, 0.5, 0.04, size=8), tmp_path)
    write_png(tmp_path / "diffuse.png", np.full((8, 8), 0.25))
    write_png(tmp_path / "roughness.png", np.broadcast_to(np.array([0.1, 0.2, 0.6]), (8, 8, 3)))
    back = load_maps_folder(tmp_path)
    assert back.d.shape == (1, 3, 8, 8) and back.r.shape == (1, 1, 8, 8)
    torch.testing.assert_close(back.d, torch.full_like(back.d, 0.25), atol=1e-4, rtol=0)
    torch.testing.assert_close(back.r, torch.full_like(back.r, 0.3), atol=1e-4, rtol=0)


def test_save_maps_folder_rejects_batches(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="batch of 2"):
        save_maps_folder(SVBRDF.constant(0.5, 0.5, 0.04, size=4, batch=2), tmp_path)


# ---- Deschaintre five-panel files --------------------------------------------------
def test_deschaintre_shared_files(deschaintre_files: list[Path]) -> None:
    for path in deschaintre_files:
        svbrdf = load_deschaintre(path)
        size = svbrdf.resolution[0]
        assert size in (256, 288), path
        assert svbrdf.shape == (1, size, size) and svbrdf.dtype == torch.float32
        assert svbrdf.d.shape[1] == 3 and svbrdf.r.shape[1] == 1 and svbrdf.s.shape[1] == 3
        svbrdf.validate(str(path))
        torch.testing.assert_close(svbrdf.n.norm(dim=1), torch.ones(1, size, size))
        assert (svbrdf.n[:, 2] > 0).float().mean() > 0.99, path


def test_deschaintre_synthetic_256_with_semicolons(tmp_path: Path) -> None:
    path = write_png(tmp_path / "0000001;Synthetic_01Xtest;1X1.png", five_panel_image(256), bits=8)
    panels = load_deschaintre_panels(path)
    assert tuple(panels) == PANEL_NAMES
    assert all(p.shape == (256, 256, 3) for p in panels.values())
    svbrdf = load_material(path)
    assert svbrdf.shape == (1, 256, 256)
    torch.testing.assert_close(svbrdf.n[0, :, 0, 0], torch.tensor([0.0, 0.0, 1.0]), atol=1e-2,
                               rtol=0)
    torch.testing.assert_close(svbrdf.r, torch.full_like(svbrdf.r, 0.4), atol=1 / 255, rtol=0)
    expected_d = torch.from_numpy(panels["diffuse"].transpose(2, 0, 1).copy())[None]
    torch.testing.assert_close(svbrdf.d, expected_d)  # stored values, no gamma


def test_albedo_gamma_applies_to_diffuse_and_specular_only(tmp_path: Path) -> None:
    path = write_png(tmp_path / "m.png", five_panel_image(32), bits=8)
    linear, decoded = load_deschaintre(path), load_deschaintre(path, albedo_gamma=2.2)
    torch.testing.assert_close(decoded.d, linear.d**2.2)
    torch.testing.assert_close(decoded.s, linear.s**2.2)
    torch.testing.assert_close(decoded.n, linear.n)
    torch.testing.assert_close(decoded.r, linear.r)
    save_maps_folder(linear, tmp_path / "mat", formats=("exr",))
    folder = load_maps_folder(tmp_path / "mat", albedo_gamma=2.2)
    torch.testing.assert_close(folder.d, decoded.d)
    torch.testing.assert_close(folder.r, decoded.r)


# ---- errors ------------------------------------------------------------------------
def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError) as exc:
        read_image(tmp_path / "nope.png")
    assert_input_error(exc, tmp_path / "nope.png", "file not found")
    with pytest.raises(InputError) as exc:
        load_material(tmp_path / "nope")
    assert_input_error(exc, tmp_path / "nope", "no such file or folder")


def test_truncated_png(tmp_path: Path) -> None:
    path = write_png(tmp_path / "cut.png", random_image(64, 64, 3))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError) as exc:
        load_deschaintre(path)
    assert_input_error(exc, path, "truncated")


def test_garbage_png(tmp_path: Path) -> None:
    path = tmp_path / "garbage.png"
    path.write_bytes(b"not an image" * 8 + b"\x00\x00\x00\x00IEND\xaeB`\x82")  # passes IEND check
    with pytest.raises(InputError) as exc:
        read_image(path)
    assert_input_error(exc, path, "not a readable image")


def test_garbage_exr(tmp_path: Path) -> None:
    path = tmp_path / "garbage.exr"
    path.write_bytes(b"\x76\x2f\x31\x01" + b"junk" * 16)  # EXR magic, then nonsense
    with pytest.raises(InputError) as exc:
        read_image(path)
    assert_input_error(exc, path, "not a readable image")


def test_unsupported_extension(tmp_path: Path) -> None:
    path = tmp_path / "maps.xyz"
    path.write_bytes(b"data")
    with pytest.raises(InputError) as exc:
        read_image(path)
    assert_input_error(exc, path, "unsupported file extension '.xyz' (expected one of .png")


def test_exr_with_nan(tmp_path: Path) -> None:
    img = random_image(4, 4, 3)
    img[0, 0, 1] = np.nan
    img[1, 2, 0] = np.inf
    path = tmp_path / "nan.exr"
    OpenEXR.File({}, {"R": img[..., 0], "G": img[..., 1], "B": img[..., 2]}).write(str(path))
    with pytest.raises(InputError) as exc:
        read_image(path)
    assert_input_error(exc, path, "contains 2 NaN/inf values")


def test_wrong_panel_count(tmp_path: Path) -> None:
    path = write_png(tmp_path / "four;panels.png", five_panel_image(16, panels=4), bits=8)
    with pytest.raises(InputError) as exc:
        load_deschaintre(path)
    assert_input_error(exc, path, "expected 5 square panels (width 5 × height), got 64×16")


def test_mismatched_map_sizes(tmp_path: Path) -> None:
    save_maps_folder(SVBRDF.constant(0.5, 0.5, 0.04, size=8), tmp_path)
    write_png(tmp_path / "specular.png", np.zeros((8, 10, 3)))
    with pytest.raises(InputError) as exc:
        load_maps_folder(tmp_path)
    assert_input_error(exc, tmp_path / "specular.png", "size 10×8 differs from normal.png (8×8)")


def test_missing_map(tmp_path: Path) -> None:
    save_maps_folder(SVBRDF.constant(0.5, 0.5, 0.04, size=8), tmp_path)
    (tmp_path / "roughness.png").unlink()
    with pytest.raises(InputError) as exc:
        load_maps_folder(tmp_path)
    assert_input_error(exc, tmp_path, "missing roughness map (looked for roughness.png, "
                       "roughness.exr)")


def test_ambiguous_map(tmp_path: Path) -> None:
    save_maps_folder(SVBRDF.constant(0.5, 0.5, 0.04, size=8), tmp_path, formats=("png", "exr"))
    with pytest.raises(InputError) as exc:
        load_maps_folder(tmp_path)
    assert_input_error(exc, tmp_path, "both normal.png and normal.exr exist")


def test_out_of_range_values_are_reported(tmp_path: Path) -> None:
    save_maps_folder(SVBRDF.constant(0.5, 0.5, 0.04, size=8), tmp_path, formats=("exr",))
    write_exr(tmp_path / "diffuse.exr", np.full((8, 8, 3), 1.5))
    with pytest.raises(InputError) as exc:
        load_maps_folder(tmp_path, albedo_gamma=2.2)
    assert_input_error(exc, tmp_path, "diffuse values span")


# ---- atomic writes -----------------------------------------------------------------
def test_atomic_write_leaves_destination_on_error(tmp_path: Path) -> None:
    dest = write_png(tmp_path / "keep.png", np.zeros((4, 4)), bits=8)
    before = dest.read_bytes()
    with pytest.raises(RuntimeError, match="boom"), atomic_write(dest) as tmp:
        assert tmp.parent == dest.parent and tmp.suffix == ".png"
        tmp.write_bytes(b"partial")
        raise RuntimeError("boom")
    assert dest.read_bytes() == before
    assert list(tmp_path.iterdir()) == [dest]


def test_atomic_write_replaces_destination(tmp_path: Path) -> None:
    dest = tmp_path / "sub" / "out.txt"
    with atomic_write(dest) as tmp:
        tmp.write_text("new")
    assert dest.read_text() == "new"
    assert list(dest.parent.iterdir()) == [dest]


# ---- damaged files -----------------------------------------------------------------
@pytest.mark.parametrize("name", ["empty.jpg", "empty.tif", "empty.png", "empty.exr"])
def test_an_empty_file_is_named_not_a_decoder_assertion(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    path.write_bytes(b"")
    with pytest.raises(InputError) as exc:
        read_image(path)
    assert_input_error(exc, path, "empty (0 bytes)")


@pytest.mark.parametrize("keep", [0.5, 0.05])
def test_a_truncated_exr_is_named(tmp_path: Path, keep: float) -> None:
    whole = write_exr(tmp_path / "whole.exr", random_image(64, 64, 3))
    cut = tmp_path / "cut.exr"
    data = whole.read_bytes()
    cut.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(InputError) as exc:
        read_image(cut)
    assert_input_error(exc, cut, "truncated")
