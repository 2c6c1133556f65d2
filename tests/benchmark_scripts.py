"""The scripts of ``benchmarks/`` as modules, for tests (benchmarks/ is not a package)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def load_script(name: str) -> ModuleType:
    """``benchmarks/NAME.py``, imported (its ``main`` not run)."""
    qualified = f"benchmarks.{name}"  # registered: dataclasses look their module up
    spec = importlib.util.spec_from_file_location(qualified, BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[qualified] = module
    spec.loader.exec_module(module)
    return module
