"""Shared fixtures. Tests reach the shared data folder only through these."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# One torch thread per test process: the suite runs one worker per core (pytest-xdist,
# pyproject.toml), and OpenMP threads that outnumber the cores spin against each other.
# Set before torch is imported; subprocesses the tests start inherit it.
os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(autouse=True)
def _plugin_discovery_scope():
    """A test's plugin folder does not stay on the search path of later tests' runs."""
    from nfp import plugins

    with plugins.discovery_scope():
        yield


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The shared folder: ``$NFP_SHARED_DIR``, else the repository's sibling ``../shared``."""
    env = os.environ.get("NFP_SHARED_DIR")
    path = Path(env) if env else Path(__file__).resolve().parents[2] / "shared"
    if not path.is_dir():
        pytest.skip(f"../shared not found (set NFP_SHARED_DIR): {path}")
    return path


@pytest.fixture(scope="session")
def deschaintre_files(shared_dir: Path) -> list[Path]:
    """The Deschaintre 2018 five-panel PNGs of the shared folder, sorted."""
    files = sorted((shared_dir / "data" / "deschaintre2018").glob("*.png"))
    if not files:
        pytest.skip(f"no Deschaintre 2018 PNGs in {shared_dir / 'data' / 'deschaintre2018'}")
    return files
