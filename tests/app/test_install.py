"""Packaging: a non-editable install runs from another directory (slow: builds a wheel)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_wheel_install_runs_from_elsewhere(tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True)
    py = venv / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", str(REPO)], check=True)
    site = Path(subprocess.run([str(py), "-c", "import nfp, pathlib; "
                                "print(pathlib.Path(nfp.__file__).parents[1])"],
                               capture_output=True, text=True, check=True, cwd=tmp_path
                               ).stdout.strip())
    assert site != REPO and (site / "nfp" / "_bundled" / "conf" / "config.yaml").is_file()
    assert not (site / "plugins").exists() and not (site / "conf").exists()
    work = tmp_path / "elsewhere"
    work.mkdir()
    res = subprocess.run([str(py), "-m", "nfp", "capture.resolution=32"], capture_output=True,
                         text=True, cwd=work)
    assert res.returncode == 0, res.stderr
    assert list(work.glob("outputs/*/*/preview.png"))
