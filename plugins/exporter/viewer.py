"""A self-contained WebGL 2 relighting viewer of the material (``viewer.html``).

One HTML file, no network access: the maps are embedded as 8-bit PNG data URIs (those of
:func:`nfp.io.export.texture_maps`), the shaders are inline. The fragment shader is the
renderer of CONVENTIONS section 3 (``nfp/physics/render.py``): one canvas pixel per map pixel at
the pixel-grid point x, a fixed camera at (0, 0, h) giving the per-pixel view vector
v = normalize(p_v - x) (no perspective projection), and a point light the user drags
over the sample (wheel or slider: its height). The displayed value is
clip(I, 0, 1)^(1/2.2).

Page API (for tests and scripting): ``window.nfpViewer = {setLight(x, y, z), render(),
ready}``; the start light comes from the URL hash, ``viewer.html#light=x,y,z`` (default:
at the camera). ``document.body.dataset.status`` is ``loading``, ``ready`` or ``error``;
errors (no WebGL 2, a shader that fails) are also shown on the page and in its title.
The page layout (template ``viewer_template.html`` next to this file, shipped with the
plugins) puts the canvas at the top-left corner, ``display_size`` CSS pixels wide.
"""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path

from nfp.io.export import png_bytes, texture_maps, write_bytes
from nfp.physics.svbrdf import SVBRDF
from nfp.registry import register

VIEWER_NAME = "viewer.html"
TEMPLATE = Path(__file__).resolve().with_name("viewer_template.html")
_PLACEHOLDER = re.compile(r"\{\{(\w+)\}\}")


def fill(template: str, values: dict[str, str]) -> str:
    """Replace each ``{{key}}`` of ``template`` by ``values[key]`` (already escaped), in
    one pass, so that a value is never scanned for placeholders itself.

    Raises:
        KeyError: when a placeholder has no value or a value no placeholder.
    """
    found = set(_PLACEHOLDER.findall(template))
    if found != values.keys():
        raise KeyError(f"viewer template placeholders {sorted(found)} != values {sorted(values)}")
    return _PLACEHOLDER.sub(lambda m: values[m.group(1)], template)


@register("exporter", "viewer")
class ViewerExporter:
    """Args: ``camera_height`` (the fixed camera at (0, 0, h); the config's is
    ``capture.near``), ``lamp_intensity`` (E; the config's is ``capture.lamp_intensity``),
    ``title`` (the page's title; ``None``: the output folder's name), ``display_size``
    (CSS width of the canvas, whose pixels are the maps' pixels)."""

    def __init__(self, camera_height: float, lamp_intensity: float, title: str | None = None,
                 display_size: int = 512) -> None:
        self.title, self.camera_height = title, camera_height
        self.lamp_intensity, self.display_size = lamp_intensity, display_size

    def __call__(self, maps: SVBRDF, folder: Path) -> list[Path]:
        """Write ``viewer.html`` into ``folder``.

        Args:
            maps: one material, ``(1, C, H, W)`` maps, H and W at least 2.

        Returns:
            ``[folder / "viewer.html"]``.
        """
        folder = Path(folder)
        h, w = maps.resolution
        if min(h, w) < 2:
            raise ValueError(f"the viewer needs maps of at least 2 x 2 pixels, got {h} x {w}")
        uris = {
            name: "data:image/png;base64," + base64.b64encode(png_bytes(tex)).decode("ascii")
            for name, tex in texture_maps(maps).items()
        }
        page = fill(TEMPLATE.read_text(encoding="utf-8"), {
            "title": html.escape(self.title or folder.resolve().name),
            "width": str(w),
            "height": str(h),
            "display_width": str(self.display_size),
            "display_height": f"{self.display_size * h / w:g}",
            "camera_height": str(float(self.camera_height)),
            "lamp_intensity": str(float(self.lamp_intensity)),
            **uris,
        })
        return [write_bytes(folder / VIEWER_NAME, page.encode("utf-8"))]
