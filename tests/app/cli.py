"""Running ``python -m nfp`` from the tests: in this process (fast: no interpreter start-up,
torch and Hydra imported once) or in a subprocess (as a user runs it, for what a process
boundary changes: entry points on another ``PYTHONPATH``, the plugin-folder environment
variable, signals)."""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


@dataclass
class CliResult:
    """What a finished command left: its exit status and what it printed."""

    returncode: int
    stdout: str
    stderr: str


def nfp(*args: str, cwd: Path | None = None) -> CliResult:
    """``python -m nfp ARGS`` in this process: :func:`nfp.__main__.main` with ``sys.argv``
    set, its exit status from ``SystemExit``, stdout and stderr captured."""
    from nfp.__main__ import main

    out, err = io.StringIO(), io.StringIO()
    argv, here, code = sys.argv, Path.cwd(), 0
    sys.argv = ["nfp", *args]
    os.chdir(cwd or REPO)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            main()
    except SystemExit as exc:  # Hydra and nfp exit with a status; None and 0 are success
        code = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
    finally:
        sys.argv = argv
        os.chdir(here)
    return CliResult(code, out.getvalue(), err.getvalue())


def nfp_subprocess(*args: str, cwd: Path | None = None, env: dict | None = None,
                   timeout: float = 300) -> subprocess.CompletedProcess:
    """``python -m nfp ARGS`` in a fresh interpreter (``env`` added to this one's)."""
    full_env = {**os.environ, "PYTHONPATH": str(REPO), **(env or {})}
    return subprocess.run([sys.executable, "-m", "nfp", *args], capture_output=True, text=True,
                          cwd=cwd or REPO, env=full_env, timeout=timeout)


def assert_clean_failure(res: CliResult | subprocess.CompletedProcess, *needles: str) -> None:
    """A refused command: non-zero status, no traceback, one last ``nfp: error:`` line that
    holds every needle."""
    assert res.returncode != 0
    err = res.stderr.strip().splitlines()
    assert "Traceback" not in res.stderr, res.stderr
    assert err and err[-1].startswith("nfp: error:"), res.stderr
    for needle in needles:
        assert needle in err[-1], (needle, err[-1])
