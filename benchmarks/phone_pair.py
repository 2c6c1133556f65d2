"""A simulated hand-held phone pair of a procedural material, to time or try the
real-capture path (``task=infer``) at any size without a camera.

    python benchmarks/phone_pair.py --size 1024 --out DIR [--far 8 --zoom 2]
    python -m nfp task=infer input.near=DIR/near.jpg input.far=DIR/far.jpg \
        infer.resolution=1024 refiner=maps hydra.run.dir=OUT

``--zoom Z`` frames the far photo by a pinhole camera with Z times the near focal length
(:func:`nfp.testing.simulate.camera_view`) and writes both EXIF focal lengths, so that
``task=infer`` measures the shots' heights (``report.json`` -> ``capture.heights``);
without it the far photo is a random hand-held view and the declared heights are used
(declare a ``--far`` other than 10 with ``capture.far=...``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from nfp import registry
from nfp.errors import ConfigError, exit_on_error
from nfp.plugins import discover
from nfp.testing.simulate import handheld_photos


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1024, help="material px per side")
    ap.add_argument("--kind", default="leather", help="procedural material kind")
    ap.add_argument("--seed", type=int, default=5, help="material seed (photos: seed 2)")
    ap.add_argument("--far", type=float, default=10.0, help="the far shot's height")
    ap.add_argument("--zoom", type=float, default=None,
                    help="frame the far photo by a camera with this zoom (EXIF focal lengths)")
    ap.add_argument("--out", type=Path, required=True, help="folder for near.jpg, far.jpg")
    args = ap.parse_args()
    discover()
    material = registry.build("material", {"name": "procedural", "seed": args.seed,
                                           "kinds": [args.kind]})(0, args.size)
    try:
        sim = handheld_photos(material, 2.414, args.far, seed=2, zoom=args.zoom)
    except ValueError as e:  # a zoom that does not fit the sample in the far photo
        raise ConfigError(f"--zoom {args.zoom}: {e}") from None
    args.out.mkdir(parents=True, exist_ok=True)  # after the photos: no empty folder
    near, far = sim.save(args.out)
    print(f"{near}\n{far}")


if __name__ == "__main__":
    exit_on_error("phone_pair", main)
