"""``task=plan``: where to hold the phone for the near and the far shot (Sec. 4.2).

Distances are in half-widths of the sample square (CONVENTIONS section 1): the near
shot at ``capture.near`` frames the square, the far shot at ``capture.far`` is taken
``far/near`` times farther away with the zoom set to ``far/near`` so that it frames
about the same area. The camera is given by its field of view (``camera.fov``, degrees,
across the diagonal of a ``camera.aspect`` frame, as phone specifications quote it) or
by ``camera.focal_mm`` and ``camera.sensor_mm`` (the sensor's short side). The square
is framed by the short side of the photo.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from nfp.errors import ConfigError
from nfp.registry import register


def short_side_half_angle(camera: DictConfig) -> tuple[float, str]:
    """Half the field of view across the photo's short side (radians), and its source."""
    if camera.get("focal_mm") and camera.get("sensor_mm"):
        f, s = float(camera.focal_mm), float(camera.sensor_mm)
        if f <= 0 or s <= 0:
            raise ConfigError("camera.focal_mm and camera.sensor_mm must be > 0")
        return math.atan(s / 2 / f), f"focal length {f:g} mm, sensor short side {s:g} mm"
    if camera.get("fov"):
        fov = float(camera.fov)
        if not 0 < fov < 180:
            raise ConfigError(f"camera.fov must be in (0, 180) degrees, got {fov}")
        aspect = float(camera.get("aspect", 4 / 3))
        short = 1 / math.hypot(1, aspect)  # short side / diagonal
        return (math.atan(math.tan(math.radians(fov) / 2) * short),
                f"{fov:g} deg diagonal field of view, aspect {aspect:.3g}")
    raise ConfigError("task=plan needs camera.fov=DEG, or camera.focal_mm=MM and "
                      "camera.sensor_mm=MM (the sensor's short side)")


def plan(camera: DictConfig, h_near: float, h_far: float, sample_cm: float) -> dict[str, Any]:
    """The capture plan for a sample of side ``sample_cm`` and the model's distances."""
    if sample_cm <= 0:
        raise ConfigError(f"camera.sample_cm must be > 0, got {sample_cm}")
    half_angle, source = short_side_half_angle(camera)
    reach = 1 / math.tan(half_angle)  # the closest height that still frames the square
    unit = sample_cm / 2
    near = max(h_near, reach)
    return {
        "camera": source,
        "sample_cm": sample_cm,
        "closest_framing_h": reach,
        "model_h_near": h_near,
        "model_h_far": h_far,
        "near_cm": near * unit,
        "far_cm": h_far * unit,
        "zoom_far": h_far / near,
        "feasible": reach <= h_near + 1e-9,
        "settings": f"capture.near={near:.4g} capture.far={h_far:.4g}",
    }


@register("task", "plan")
def plan_task(cfg: DictConfig, out_dir: Path) -> dict[str, Any]:
    """Print the near/far distances and the far shot's zoom for ``cfg.camera``."""
    p = plan(cfg.camera, float(cfg.capture.near), float(cfg.capture.far),
             float(cfg.camera.get("sample_cm", 10.0)))
    print(f"nfp plan ({p['camera']}; sample {p['sample_cm']:g} cm wide):")
    print(f"  near shot: {p['near_cm']:.1f} cm above the sample's centre (flash on; the "
          "photo frames the sample)")
    print(f"  far shot:  {p['far_cm']:.1f} cm above it, zoom {p['zoom_far']:.2f}x, framing "
          "about the same area")
    if not p["feasible"]:
        print(f"  note: this camera frames the sample no closer than h={p['closest_framing_h']:.3g}"
              f" half-widths, farther than the model's h_N={p['model_h_near']:g}; use a wider "
              "lens, a smaller sample area, or a model trained for these distances")
    print(f"  settings: {p['settings']}")
    return p
