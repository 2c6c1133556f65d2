"""JSON records (report.json, metrics.json, ...) that every JSON reader can parse.

Python's ``json`` writes a NaN or an infinity as the bare words ``NaN`` and ``Infinity``,
which strict parsers (a browser's ``JSON.parse``, ``jq`` before 1.7, most languages'
standard libraries) refuse. A record's value that is not a finite number means "not
measured" (a K_L whose centre clipped, say), so it is written as ``null``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from nfp.io.images import atomic_write


def finite(value: Any) -> Any:
    """``value`` with every non-finite float, at any depth of dicts, lists and tuples,
    replaced by ``None`` (tuples become lists, as JSON has them)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    return value


def json_text(value: Any, indent: int | None = 2) -> str:
    """``value`` as strict JSON text (non-finite numbers as ``null``)."""
    return json.dumps(finite(value), indent=indent, allow_nan=False)


def write_json(path: str | Path, value: Any, indent: int | None = 2) -> Path:
    """Write ``value`` to ``path`` as strict JSON, whole or not at all
    (:func:`~nfp.io.images.atomic_write`); returns ``path`` as a ``Path``."""
    path = Path(path)
    with atomic_write(path) as tmp:
        tmp.write_text(json_text(value, indent))
    return path
