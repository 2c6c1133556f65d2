"""A simulated hand-held phone pair of a procedural material, to time or try the
real-capture path (``task=infer``) at any size without a camera.

    python benchmarks/phone_pair.py --size 1024 --out DIR
    python -m nfp task=infer input.near=DIR/near.jpg input.far=DIR/far.jpg \
        infer.resolution=1024 refiner=maps hydra.run.dir=OUT
"""

from __future__ import annotations

import argparse
from pathlib import Path

from nfp import registry
from nfp.errors import exit_on_error
from nfp.plugins import discover
from nfp.testing.simulate import handheld_photos


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1024, help="material px per side")
    ap.add_argument("--kind", default="leather", help="procedural material kind")
    ap.add_argument("--seed", type=int, default=5, help="material seed (photos: seed 2)")
    ap.add_argument("--out", type=Path, required=True, help="folder for near.jpg, far.jpg")
    args = ap.parse_args()
    discover()
    material = registry.build("material", {"name": "procedural", "seed": args.seed,
                                           "kinds": [args.kind]})(0, args.size)
    args.out.mkdir(parents=True, exist_ok=True)  # after the material: no empty folder
    near, far = handheld_photos(material, 2.414, 10.0, seed=2).save(args.out)
    print(f"{near}\n{far}")


if __name__ == "__main__":
    exit_on_error("phone_pair", main)
