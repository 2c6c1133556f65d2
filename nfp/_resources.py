"""Locations of the built-in configs and plugins.

In a source checkout (and an editable install) they are the top-level ``conf/`` and
``plugins/`` folders; in a wheel they ship as ``nfp/_bundled/{conf,plugins}``.
"""

from __future__ import annotations

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent


def _locate(name: str) -> Path:
    for candidate in (PACKAGE_DIR / "_bundled" / name, PACKAGE_DIR.parent / name):
        if candidate.is_dir():
            return candidate
    raise RuntimeError(
        f"nfp is installed without its '{name}' folder (looked in {PACKAGE_DIR / '_bundled'} "
        f"and {PACKAGE_DIR.parent}); reinstall the package"
    )


CONF_DIR = _locate("conf")
PLUGINS_DIR = _locate("plugins")
MODELS_DIR = PACKAGE_DIR / "models"  # the shipped models (MODEL_CARD.md); wheels carry them
