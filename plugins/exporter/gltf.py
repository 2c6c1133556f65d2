"""glTF 2.0 export: the material on one textured quad (``material.gltf`` + ``gltf_*`` files).

Geometry: the sample square keeps our coordinates, the XY plane facing +Z, scaled to
``size`` glTF units (metres) across. glTF is +Y up and its default camera looks down -Z,
so the sample stands upright, face-on, and its tangent frame is ours: tangent +x,
bitangent +y, normal +z. UVs follow glTF (v = 0 is image row 0, the top edge) and are
inset by half a texel, so that texel (i, j) lands on our pixel-grid point
x = -1 + 2j/(W-1), y = 1 - 2i/(H-1) (CONVENTIONS section 1).

Material: metallic-roughness with ``KHR_materials_specular``.
- baseColorTexture = sRGB(d); metallicRoughnessTexture: G = max(r, 0.05) (glTF's
  alpha = roughness^2 as ours; our renderer's floor is baked in), B = metallic = 0;
  normalTexture = (n + 1) / 2 (tangent space, +Y up like ours).
- F0: glTF's dielectric F0 = min(0.04 * specularColorFactor * specularColorTexture, 1)
  * specularFactor at the default ior 1.5, so specularColorTexture = sRGB(s) with
  specularColorFactor = 25 gives F0 = s.

glTF's BRDF is not ours, so a glTF renderer shows the material only approximately:
its diffuse lobe is weighted by (1 - F) (energy conserving; ours adds d/pi unweighted),
its masking term is the height-correlated Smith-GGX visibility (ours: Schlick-Smith with
k = alpha/2), its Fresnel is Schlick's (1 - v.h)^5 with F90 = specularFactor, and its
lights (punctual lights, environment maps) carry no E = 16 convention.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from nfp.io.export import png_bytes, texture_maps, write_bytes
from nfp.physics.svbrdf import SVBRDF
from nfp.registry import register

GLTF_NAME = "material.gltf"
BUFFER_NAME = "gltf_mesh.bin"
# glTF enums (the spec's WebGL constants).
_FLOAT, _UNSIGNED_SHORT = 5126, 5123
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_LINEAR, _LINEAR_MIPMAP_LINEAR, _CLAMP_TO_EDGE = 9729, 9987, 33071
_TRIANGLES = 4
_ACCESSOR_TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4"}
# F0 of a dielectric of glTF's default ior 1.5: ((1.5 - 1) / (1.5 + 1))^2.
_IOR_F0 = 0.04


def quad(size: float, height: int, width: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The quad's vertex attributes (4 vertices: top-left, top-right, bottom-right,
    bottom-left) and its two counter-clockwise (seen from +Z) triangles.

    Returns:
        ``{"POSITION": (4, 3), "NORMAL": (4, 3), "TANGENT": (4, 4), "TEXCOORD_0": (4, 2)}``
        float32 and indices ``(6,)`` uint16.
    """
    corners = np.array([[-1, 1], [1, 1], [1, -1], [-1, -1]], np.float32)
    # Half-texel inset: texel centre (j + 0.5) / W sits at x = -1 + 2j/(W-1).
    u = 0.5 / width + (corners[:, 0] + 1) / 2 * (width - 1) / width
    v = 0.5 / height + (1 - corners[:, 1]) / 2 * (height - 1) / height
    attributes = {
        "POSITION": np.column_stack([corners * size / 2, np.zeros(4)]),
        "NORMAL": np.tile([0, 0, 1], (4, 1)),
        "TANGENT": np.tile([1, 0, 0, 1], (4, 1)),  # w = +1: bitangent = normal x tangent = +y
        "TEXCOORD_0": np.column_stack([u, v]),
    }
    indices = np.array([0, 3, 2, 0, 2, 1], np.uint16)
    return {k: a.astype(np.float32) for k, a in attributes.items()}, indices


def pack(arrays: list[tuple[np.ndarray, int]]) -> tuple[bytes, list[dict], list[dict]]:
    """One buffer holding ``arrays``, each with its own buffer view (4-byte aligned).

    Args:
        arrays: ``(data, target)`` pairs; data is ``(count, components)`` float32 or
            ``(count,)`` uint16.

    Returns:
        The buffer bytes, the buffer views and the accessors (with min/max), in order.
    """
    blob, views, accessors = bytearray(), [], []
    for data, target in arrays:
        blob += bytes(-len(blob) % 4)
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": data.nbytes,
                      "target": target})
        blob += data.tobytes()
        flat = data.reshape(len(data), -1)
        accessors.append({
            "bufferView": len(views) - 1,
            "componentType": _FLOAT if data.dtype == np.float32 else _UNSIGNED_SHORT,
            "count": len(data),
            "type": _ACCESSOR_TYPES[flat.shape[1]],
            "min": flat.min(axis=0).tolist(),
            "max": flat.max(axis=0).tolist(),
        })
    return bytes(blob), views, accessors


@register("exporter", "gltf")
class GltfExporter:
    """Args: ``title`` (the material's name; ``None``: the output folder's name),
    ``size`` (the quad's side length in glTF units)."""

    def __init__(self, title: str | None = None, size: float = 2.0) -> None:
        self.title, self.size = title, size

    def __call__(self, maps: SVBRDF, folder: Path) -> list[Path]:
        """Write ``material.gltf``, its buffer and its four textures into ``folder``.

        Args:
            maps: one material, ``(1, C, H, W)`` maps.

        Returns:
            The paths written, ``material.gltf`` first.
        """
        folder = Path(folder)
        title = self.title or folder.resolve().name
        tex = texture_maps(maps)
        r = tex["roughness"].clamp_min(0.05)
        images = {
            "gltf_basecolor.png": tex["diffuse"],
            # R is unused by glTF (occlusion when packed as ORM): 1 = unoccluded.
            "gltf_metallic_roughness.png": torch.cat([torch.ones_like(r), r, torch.zeros_like(r)]),
            "gltf_normal.png": tex["normal"],
            "gltf_specular_color.png": tex["specular"],
        }
        h, w = maps.resolution
        attributes, indices = quad(self.size, h, w)
        blob, views, accessors = pack(
            [*((a, _ARRAY_BUFFER) for a in attributes.values()), (indices, _ELEMENT_ARRAY_BUFFER)]
        )
        doc = _document(title, list(attributes), list(images))
        doc |= {"buffers": [{"uri": BUFFER_NAME, "byteLength": len(blob)}],
                "bufferViews": views, "accessors": accessors}

        written = [write_bytes(folder / name, png_bytes(img)) for name, img in images.items()]
        written.append(write_bytes(folder / BUFFER_NAME, blob))
        # The document last: it only appears once everything it references exists.
        text = json.dumps(doc, indent=1) + "\n"
        return [write_bytes(folder / GLTF_NAME, text.encode()), *written]


def _document(title: str, attributes: list[str], images: list[str]) -> dict[str, Any]:
    """The glTF JSON less its buffer, views and accessors: accessor i is ``attributes[i]``,
    the one after them the indices; texture i is ``images[i]`` (base colour, metallic-
    roughness, normal, specular colour)."""
    base, metal_rough, normal, specular = ({"index": i} for i in range(len(images)))
    material: dict[str, Any] = {
        "name": title,
        "pbrMetallicRoughness": {
            "baseColorTexture": base,
            "metallicRoughnessTexture": metal_rough,
            "metallicFactor": 1.0,
            "roughnessFactor": 1.0,
        },
        "normalTexture": normal,
        "extensions": {"KHR_materials_specular": {
            "specularFactor": 1.0,
            "specularColorFactor": [1 / _IOR_F0] * 3,
            "specularColorTexture": specular,
        }},
    }
    return {
        "asset": {"version": "2.0", "generator": "nfp (plugins/exporter/gltf.py)"},
        "extensionsUsed": ["KHR_materials_specular"],
        "scene": 0,
        "scenes": [{"name": title, "nodes": [0]}],
        "nodes": [{"name": title, "mesh": 0}],
        "meshes": [{"name": title, "primitives": [{
            "attributes": {k: i for i, k in enumerate(attributes)},
            "indices": len(attributes), "material": 0, "mode": _TRIANGLES,
        }]}],
        "materials": [material],
        "samplers": [{"magFilter": _LINEAR, "minFilter": _LINEAR_MIPMAP_LINEAR,
                      "wrapS": _CLAMP_TO_EDGE, "wrapT": _CLAMP_TO_EDGE}],
        "images": [{"uri": name, "mimeType": "image/png"} for name in images],
        "textures": [{"sampler": 0, "source": i} for i in range(len(images))],
    }
