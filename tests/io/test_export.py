"""Exporters (plugins/exporter/): glTF 2.0 structure and the WebGL viewer, in headless
Chromium when one is installed."""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

import nfp.plugins
from nfp import registry
from nfp.app.loading import compose_config
from nfp.errors import ConfigError
from nfp.io import read_image
from nfp.io.export import run_exporters, srgb_decode
from nfp.physics.render import render, to_ldr
from nfp.physics.svbrdf import SVBRDF, normalize

SIZE = 64
CAMERA = (0.0, 0.0, 2.414)
E = 16.0
# Half an 8-bit step, and its size after sRGB decoding (the decode's slope is <= 2.4 / 1.055).
HALF_STEP = 0.5 / 255 + 1e-6
HALF_STEP_SRGB = HALF_STEP * 2.4 / 1.055
# glTF componentType -> numpy dtype; accessor type -> components.
DTYPES = {5126: np.float32, 5123: np.uint16}
COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}
MAP_NAMES = ("normal", "diffuse", "roughness", "specular")
DISPLAY = 512  # conf/exporter/viewer.yaml's display_size: 8 CSS pixels per map pixel


def build_exporter(name: str) -> Callable[[SVBRDF, Path], list[Path]]:
    """The exporter as the default config builds it (``exporters.<name>``)."""
    node = compose_config().exporters[name]
    return registry.build("exporter", OmegaConf.to_container(node, resolve=True))


@pytest.fixture(scope="module")
def maps() -> SVBRDF:
    """A dielectric (F0 about 0.05, so that the shape of Fresnel's curve shows) with
    bumps, ``(1, C, SIZE, SIZE)``."""
    nfp.plugins.discover()
    return registry.build("material", {"name": "procedural", "seed": 3})(4, SIZE)


# ---- glTF ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def gltf(tmp_path_factory: pytest.TempPathFactory, maps: SVBRDF) -> tuple[Path, list[Path]]:
    folder = tmp_path_factory.mktemp("gltf")
    return folder, build_exporter("gltf")(maps, folder)


def accessor_data(doc: dict, index: int, blob: bytes) -> np.ndarray:
    """Accessor ``index`` decoded from the buffer, ``(count, components)``."""
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    dtype, comps = np.dtype(DTYPES[acc["componentType"]]), COMPONENTS[acc["type"]]
    assert view["byteOffset"] % dtype.itemsize == 0
    assert view["byteLength"] == acc["count"] * comps * dtype.itemsize
    assert view["byteOffset"] + view["byteLength"] <= len(blob)
    data = np.frombuffer(blob, dtype, acc["count"] * comps, view["byteOffset"])
    return data.reshape(acc["count"], comps)


def test_gltf_structure(gltf: tuple[Path, list[Path]]) -> None:
    folder, written = gltf
    assert written[0] == folder / "material.gltf"
    assert sorted(folder.iterdir()) == sorted(written)  # and no temp files left behind
    assert all(p.name.startswith("gltf_") for p in written[1:])
    doc = json.loads(written[0].read_text())
    assert doc["asset"]["version"] == "2.0"
    assert "KHR_materials_specular" in doc["extensionsUsed"]

    uris = [b["uri"] for b in doc["buffers"]] + [i["uri"] for i in doc["images"]]
    assert sorted(folder / u for u in uris) == sorted(written[1:])  # relative, all present
    (buffer,) = doc["buffers"]
    blob = (folder / buffer["uri"]).read_bytes()
    assert buffer["byteLength"] == len(blob)

    (prim,) = doc["meshes"][doc["nodes"][doc["scenes"][doc["scene"]]["nodes"][0]]["mesh"]][
        "primitives"]
    attr = {k: accessor_data(doc, i, blob) for k, i in prim["attributes"].items()}
    pos_acc = doc["accessors"][prim["attributes"]["POSITION"]]
    np.testing.assert_array_equal(pos_acc["min"], attr["POSITION"].min(0))
    np.testing.assert_array_equal(pos_acc["max"], attr["POSITION"].max(0))
    pos, uv = attr["POSITION"], attr["TEXCOORD_0"]
    np.testing.assert_array_equal(np.abs(pos[:, :2]), 1)  # the sample square, z = 0
    np.testing.assert_array_equal(pos[:, 2], 0)
    np.testing.assert_array_equal(attr["NORMAL"], np.tile([0, 0, 1], (4, 1)))
    tangent = attr["TANGENT"]
    bitangent = np.cross(attr["NORMAL"], tangent[:, :3]) * tangent[:, 3:]
    np.testing.assert_array_equal(bitangent, np.tile([0, 1, 0], (4, 1)))  # normal map +y = up
    # UV -> texel centre (j, i) lands on the pixel-grid point of CONVENTIONS section 1.
    np.testing.assert_allclose(uv[:, 0] * SIZE - 0.5, (pos[:, 0] + 1) / 2 * (SIZE - 1), atol=1e-4)
    np.testing.assert_allclose(uv[:, 1] * SIZE - 0.5, (1 - pos[:, 1]) / 2 * (SIZE - 1), atol=1e-4)

    tris = accessor_data(doc, prim["indices"], blob).reshape(-1, 3)
    assert prim.get("mode", 4) == 4 and tris.shape == (2, 3) and tris.max() < len(pos)
    a, b, c = (pos[tris[:, k]] for k in range(3))
    assert (np.cross(b - a, c - a)[:, 2] > 0).all()  # counter-clockwise, facing +z


def test_gltf_textures(gltf: tuple[Path, list[Path]], maps: SVBRDF) -> None:
    folder, written = gltf
    doc = json.loads(written[0].read_text())
    (mat,) = doc["materials"]
    pbr, spec = mat["pbrMetallicRoughness"], mat["extensions"]["KHR_materials_specular"]

    def image(ref: dict) -> torch.Tensor:
        uri = doc["images"][doc["textures"][ref["index"]]["source"]]["uri"]
        a = read_image(folder / uri)
        assert a.shape == (SIZE, SIZE, 3)
        return torch.from_numpy(a).permute(2, 0, 1)

    def close(got: torch.Tensor, want: torch.Tensor, atol: float) -> None:
        torch.testing.assert_close(got, want, atol=atol, rtol=0)

    close(srgb_decode(image(pbr["baseColorTexture"])), maps.d[0], HALF_STEP_SRGB)
    metal_rough = image(pbr["metallicRoughnessTexture"])
    close(metal_rough[1:2], maps.r[0].clamp_min(0.05), HALF_STEP)
    assert pbr.get("metallicFactor", 1.0) * metal_rough[2].max() == 0  # dielectric
    close(image(mat["normalTexture"]) * 2 - 1, maps.n[0], 2 * HALF_STEP)
    # glTF: F0 = min(((ior - 1) / (ior + 1))^2 * factor * texture, 1) * specularFactor.
    assert "ior" not in mat["extensions"]  # the default 1.5 -> 0.04
    factor = torch.tensor(spec["specularColorFactor"]).view(3, 1, 1)
    f0 = (0.04 * factor * srgb_decode(image(spec["specularColorTexture"]))).clamp(max=1)
    close(f0 * spec.get("specularFactor", 1.0), maps.s[0], HALF_STEP_SRGB)


# ---- viewer --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def viewer(tmp_path_factory: pytest.TempPathFactory, maps: SVBRDF) -> Path:
    folder = tmp_path_factory.mktemp("viewer")
    exporter = build_exporter("viewer")
    assert (exporter.display_size, exporter.camera_height, exporter.lamp_intensity) == (
        DISPLAY, CAMERA[2], E)
    (page,) = exporter(maps, folder)
    assert page == folder / "viewer.html"
    return page


def embedded_maps(page: Path) -> SVBRDF:
    """The maps decoded from the viewer's data-URI textures, ``(1, C, SIZE, SIZE)``."""
    text = page.read_text()
    maps = {}
    for name in MAP_NAMES:
        (data,) = re.findall(rf'<img id="{name}"[^>]* src="data:image/png;base64,([^"]+)"', text)
        raw = cv2.imdecode(np.frombuffer(base64.b64decode(data), np.uint8), cv2.IMREAD_UNCHANGED)
        assert raw.shape[:2] == (SIZE, SIZE), name
        rgb = raw[:, :, None] if raw.ndim == 2 else cv2.cvtColor(raw, cv2.COLOR_BGR2RGB)
        maps[name] = torch.from_numpy(rgb / np.float32(255)).permute(2, 0, 1)[None]
    assert maps["roughness"].shape[1] == 1
    return SVBRDF(normalize(maps["normal"] * 2 - 1), srgb_decode(maps["diffuse"]),
                  maps["roughness"], srgb_decode(maps["specular"]))


def test_viewer_self_contained(viewer: Path, maps: SVBRDF) -> None:
    text = viewer.read_text()
    assert "http://" not in text and "https://" not in text and "<link" not in text
    sources = re.findall(r'\bsrc="([^"]*)"', text)  # images and scripts alike
    assert len(sources) == 4 and all(s.startswith("data:image/png;base64,") for s in sources)
    got = embedded_maps(viewer)
    torch.testing.assert_close(got.d, maps.d, atol=HALF_STEP_SRGB, rtol=0)
    torch.testing.assert_close(got.r, maps.r, atol=HALF_STEP, rtol=0)


def test_exporter_configs_follow_the_run_config(maps: SVBRDF, tmp_path: Path) -> None:
    """conf/exporters values reach the exporters: the viewer's camera is capture.near
    (4 under capture=real), overrides apply, and infer.exporters picks which run."""
    cfg = compose_config(["capture=real", "exporters.viewer.display_size=300",
                          "exporters.gltf.size=3.0", "exporters.viewer.title=mine"])
    written = run_exporters(cfg, maps, tmp_path, "run title")
    assert {p.name for p in written} >= {"material.gltf", "viewer.html"}
    page = (tmp_path / "viewer.html").read_text()
    assert 'data-camera="4.0"' in page and 'data-intensity="16.0"' in page
    assert "width: 300px; height: 300px;" in page
    assert "<title>mine - nfp viewer</title>" in page
    doc = json.loads((tmp_path / "material.gltf").read_text())
    assert doc["materials"][0]["name"] == "run title"
    assert doc["accessors"][0]["max"][0] == pytest.approx(1.5)  # the quad's half side
    only = compose_config(["infer.exporters=[gltf]"])
    assert run_exporters(only, maps, tmp_path / "g", "t")[0].name == "material.gltf"
    assert not (tmp_path / "g" / "viewer.html").exists()
    with pytest.raises(ConfigError, match=r"infer.exporters names 'usdz'.*exporters.usdz"):
        run_exporters(compose_config(["infer.exporters=[usdz]"]), maps, tmp_path / "u", "t")


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# Software WebGL (SwiftShader): no GPU needed.
CHROMIUM_FLAGS = ("--headless=new", "--no-sandbox", "--disable-gpu", "--use-gl=angle",
                  "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--enable-logging=stderr", "--v=0", "--hide-scrollbars",
                  "--force-device-scale-factor=1", "--dump-dom")
# SwiftShader reports its readback stalls as console messages; they are not page errors.
BENIGN_CONSOLE = "GL Driver Message (OpenGL, Performance"


def open_viewer(page: Path, shot: Path, hash_: str, *flags: str) -> tuple[str, np.ndarray]:
    """Load ``page#hash_`` in headless Chromium, screenshot to ``shot``; fail on console
    messages.

    Returns:
        The DOM after the load event, and the canvas's pixels ``(SIZE, SIZE, 3)`` in
        [0, 1]: the centre of each map pixel's square of CSS pixels.
    """
    cmd = [CHROMIUM, *CHROMIUM_FLAGS, *flags, f"--user-data-dir={shot.with_suffix('.profile')}",
           f"--screenshot={shot}", f"--window-size={DISPLAY + 400},{DISPLAY + 80}",
           f"{page.as_uri()}#{hash_}"]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False)
    assert run.returncode == 0, run.stderr[-2000:]
    console = [line for line in run.stderr.splitlines()
               if (":CONSOLE" in line and BENIGN_CONSOLE not in line) or "Uncaught" in line]
    assert not console, console
    pixels = cv2.cvtColor(cv2.imread(str(shot)), cv2.COLOR_BGR2RGB)  # canvas at the top left
    step = DISPLAY // SIZE
    return run.stdout, pixels[step // 2:DISPLAY:step, step // 2:DISPLAY:step] / np.float32(255)


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium/chromium-browser binary on PATH "
                    "(Debian: apt-get install chromium)")
def test_viewer_in_headless_chromium(viewer: Path, maps: SVBRDF, tmp_path: Path) -> None:
    # Over the sample (the marker shows), and outside it, low and grazing (no marker).
    over, grazing = (0.3, -0.2, 2.414), (-1.3, -1.3, 0.3)
    shots = {}
    for k, light in enumerate((over, grazing)):
        dom, shots[light] = open_viewer(viewer, tmp_path / f"shot{k}.png",
                                        "light=" + ",".join(map(str, light)))
        title = re.search(r"<title>(.*?)</title>", dom).group(1)
        assert 'data-status="ready"' in dom and title.endswith(" - nfp viewer"), title

    changed = (np.abs(shots[over] - shots[grazing]).max(-1) > 0.05).mean()
    assert changed > 0.3, f"only {changed:.1%} of the pixels changed with the light"

    def error(source: SVBRDF, light: tuple[float, float, float]) -> np.ndarray:
        want = to_ldr(render(source, light, CAMERA, E))[0].permute(1, 2, 0).numpy()
        return np.abs(shots[light] - want)

    # nfp.physics.render on the very textures the page shows matches every pixel to within one
    # output level (the page's value is 8-bit), where the grazing light makes the
    # Smith k and Fresnel's form show; the marker's few pixels only move the mean.
    textures = embedded_maps(viewer)
    worst = error(textures, grazing).max()
    assert worst <= 1 / 255 + 1e-4, f"viewer vs nfp.physics.render, same textures: max {worst:.4f}"
    mean = error(textures, over).mean()
    assert mean < 0.005, f"viewer vs nfp.physics.render, same textures: mean {mean:.4f}"
    # And the original maps, through the viewer's 8-bit textures: a few % at most.
    mean = error(maps, over).mean()
    assert mean < 0.02, f"viewer vs nfp.physics.render of the maps: mean {mean:.4f}"


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium/chromium-browser binary on PATH")
def test_viewer_reports_missing_webgl(viewer: Path, tmp_path: Path) -> None:
    dom, _ = open_viewer(viewer, tmp_path / "shot.png", "", "--disable-webgl")
    assert 'data-status="error"' in dom and "WebGL 2 is not available" in dom
