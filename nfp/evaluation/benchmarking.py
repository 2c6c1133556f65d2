"""Measurement helpers of ``task=bench``: timing, memory of a fresh process, the machine.

Every figure is the median of ``repeats`` timed runs after ``warmup`` untimed ones
(:func:`time_call`). Peak memory is measured in a fresh interpreter per configuration
(:func:`run_child`), so one configuration's allocations never inflate another's.

On Linux the peak is the child's ``VmHWM`` (``/proc/self/status``), reset after the
set-up so the workload's own peak is visible. ``getrusage().ru_maxrss`` is reported
too but is not used: it survives ``exec``, so a child starts with the parent's peak
RSS at spawn time (a parent holding 2 GB gives every child ``ru_maxrss >= 2 GB``).

The child side runs as ``python -m nfp.evaluation.benchmarking`` with a JSON request on stdin.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch

from nfp._resources import PACKAGE_DIR
from nfp.errors import ConfigError
from nfp.evaluation.protocol import markdown_table

KIB = 1024


class ChildError(RuntimeError):
    """A benchmark child process that failed, ran out of time or returned nothing."""


@dataclass
class Timing:
    """Seconds of the ``repeats`` timed runs (after ``warmup`` untimed ones) and their median."""

    median_s: float
    times_s: list[float]
    warmup: int


def time_call(fn: Callable[[], Any], repeats: int, warmup: int,
              device: torch.device | None = None) -> Timing:
    """Time ``fn()``: ``warmup`` untimed calls, then ``repeats`` timed ones.

    On a CUDA ``device`` each timed call ends with a synchronisation, so queued kernels
    are inside the time they belong to.
    """
    if repeats < 1 or warmup < 0:
        raise ConfigError(f"bench: repeats must be >= 1 and warmup >= 0, got {repeats}, "
                          f"{warmup}")

    def sync() -> None:
        if device is not None and device.type == "cuda":
            torch.cuda.synchronize(device)

    for _ in range(warmup):
        fn()
    sync()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - start)
    return Timing(statistics.median(times), times, warmup)


# ---- memory ------------------------------------------------------------------------
def ru_maxrss_kib() -> int:
    """``getrusage(RUSAGE_SELF).ru_maxrss`` in KiB (Linux reports KiB, macOS bytes)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak // KIB if sys.platform == "darwin" else peak


def memory_kib() -> tuple[int, int]:
    """``(current, peak)`` resident set size of this process in KiB: ``VmRSS`` and
    ``VmHWM`` on Linux, ``ru_maxrss`` for both elsewhere."""
    try:
        lines = Path("/proc/self/status").read_text().splitlines()
        fields = dict(line.split(":", 1) for line in lines if ":" in line)
        return int(fields["VmRSS"].split()[0]), int(fields["VmHWM"].split()[0])
    except (OSError, KeyError, ValueError):
        peak = ru_maxrss_kib()
        return peak, peak


def reset_peak_memory() -> bool:
    """Reset the peak RSS (``VmHWM``) to the current RSS (Linux >= 4.0); False if not possible."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return False
    return True


@dataclass
class ChildResult:
    """Timing and memory of one workload in a fresh interpreter (memory in KiB).

    Attributes:
        setup_rss_kib: resident right after the imports and the set-up (model build,
            inputs).
        peak_rss_kib: the child's peak, set-up included.
        run_peak_rss_kib: the peak during the warm-up and timed runs (equal to
            ``peak_rss_kib`` where the peak cannot be reset).
        ru_maxrss_kib: ``getrusage``'s figure, which includes the parent's RSS at spawn.
        gpu_peak_kib: ``torch.cuda.max_memory_allocated`` on a CUDA device, else None.
    """

    timing: Timing
    setup_rss_kib: int
    peak_rss_kib: int
    run_peak_rss_kib: int
    ru_maxrss_kib: int
    gpu_peak_kib: int | None


def run_child(job: str, params: dict[str, Any], *, device: str, repeats: int, warmup: int,
              threads: int, timeout_s: float) -> ChildResult:
    """Run ``job`` in a fresh interpreter and measure it there.

    Args:
        job: ``"module:function"``; ``function(device=device, **params)`` does the set-up
            and returns the workload, a callable without arguments.
        params: JSON-serialisable keyword arguments of the set-up.
        threads: ``torch.set_num_threads`` of the child (the parent's setting does not
            carry over to a new process).
        timeout_s: limit for the whole child.

    Raises:
        ChildError: the child failed or timed out (the message ends with its stderr).
    """
    # The child must import this very nfp, also from a checkout that is not installed.
    root = str(PACKAGE_DIR.parent)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (root, os.environ.get("PYTHONPATH")) if p)}
    with tempfile.TemporaryDirectory(prefix="nfp-bench-") as tmp:
        out = Path(tmp) / "result.json"
        request = {"job": job, "params": params, "device": device, "repeats": repeats,
                   "warmup": warmup, "threads": threads, "result": str(out)}
        try:
            proc = subprocess.run([sys.executable, "-m", "nfp.evaluation.benchmarking"], env=env,
                                  input=json.dumps(request), capture_output=True, text=True,
                                  timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise ChildError(f"{job}: no result within {timeout_s:g} s") from None
        if proc.returncode != 0 or not out.is_file():
            tail = " | ".join(proc.stderr.strip().splitlines()[-3:])
            raise ChildError(f"{job} exited with {proc.returncode}: {tail}")
        data = json.loads(out.read_text())
    return ChildResult(timing=Timing(**data.pop("timing")), **data)


def _child_main() -> None:
    """The child side of :func:`run_child`: set up, time, measure, write the result."""
    request = json.load(sys.stdin)
    torch.set_num_threads(int(request["threads"]))
    module, name = request["job"].split(":")
    device = torch.device(request["device"])
    workload = getattr(importlib.import_module(module), name)(device=request["device"],
                                                              **request["params"])
    setup_rss, setup_peak = memory_kib()
    reset = reset_peak_memory()
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    timing = time_call(workload, int(request["repeats"]), int(request["warmup"]), device)
    run_peak = memory_kib()[1]
    result = ChildResult(
        timing, setup_rss, max(setup_peak, run_peak) if reset else run_peak, run_peak,
        ru_maxrss_kib(),
        torch.cuda.max_memory_allocated(device) // KIB if device.type == "cuda" else None)
    Path(request["result"]).write_text(json.dumps(asdict(result)))


# ---- reporting ---------------------------------------------------------------------
def describe_machine(device: torch.device) -> dict[str, Any]:
    """CPU model, cores, torch threads and version, device, Python, load average."""
    try:
        cpuinfo = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        cpuinfo = []
    cpu = next((line.split(":", 1)[1].strip() for line in cpuinfo
                if line.startswith("model name")), platform.processor() or "unknown")
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    name = str(device)
    if device.type == "cuda":
        name += f" ({torch.cuda.get_device_name(device)})"
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "usable_cores": usable,
        "torch_threads": torch.get_num_threads(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "torch": torch.__version__,
        "device": name,
        "python": platform.python_version(),
        "platform": platform.platform(),
        # Other work on the machine slows every figure: recorded so a reader can tell.
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }


def fmt(value: Any) -> Any:
    """A table cell: floats with 4 significant digits, everything else as it is."""
    if isinstance(value, float) and math.isfinite(value):
        return f"{value:.4g}"
    return value


def table(header: list[str], rows: list[list[Any]]) -> str:
    """A Markdown table of ``rows`` (``None`` shows as ``n/a``)."""
    return markdown_table(header, [[fmt(v) for v in row] for row in rows])


def mib(kib: int | None) -> float | None:
    return None if kib is None else kib / KIB


if __name__ == "__main__":
    _child_main()
