"""Image and SVBRDF-map input/output."""

from __future__ import annotations

from nfp.io.images import (
    IMAGE_EXTENSIONS,
    atomic_write,
    read_image,
    to_numpy_image,
    write_exr,
    write_png,
)
from nfp.io.maps import (
    MAP_FORMATS,
    PANEL_NAMES,
    load_deschaintre,
    load_deschaintre_panels,
    load_maps_folder,
    load_material,
    save_maps_folder,
)

__all__ = [
    "IMAGE_EXTENSIONS",
    "MAP_FORMATS",
    "PANEL_NAMES",
    "atomic_write",
    "load_deschaintre",
    "load_deschaintre_panels",
    "load_maps_folder",
    "load_material",
    "read_image",
    "save_maps_folder",
    "to_numpy_image",
    "write_exr",
    "write_png",
]
