"""glibc ``malloc`` settings for training on a CPU.

PyTorch's CPU tensors come from ``malloc``. glibc serves an allocation above its mmap
threshold (adaptive, at most 32 MB on 64-bit systems) with fresh pages from ``mmap`` and
hands them back to the kernel on ``free``, so the next step's tensor of that size is
page-faulted and zero-filled again. The CPU recipe's largest activations (batch 4 x 32
channels x 256 x 256 float32, 33.5 MB) are above that limit: a 1x1 convolution of that
size took 27 ms instead of 7.5 ms, and two side-by-side joint steps 4.7 s instead of 4.0 s
(``benchmarks/README.md``, "Session 20: freed memory kept"). Serving every allocation
from the heap and keeping freed memory there for reuse removes those faults; the cost is
that the process keeps its peak heap until it exits, which a training run reaches in its
first step anyway.
"""

from __future__ import annotations

import ctypes

# mallopt parameters (glibc's malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_MAX = -1, -4
# Free memory at the heap's top is given back only above this size (mallopt takes an int).
_TRIM_THRESHOLD = 2**31 - 1


def keep_freed_memory() -> bool:
    """Make glibc's malloc serve every allocation from its heap and keep freed memory for
    reuse (``mallopt(M_MMAP_MAX, 0)``, ``mallopt(M_TRIM_THRESHOLD, 2 GB)``), for this
    process and the data workers it forks afterwards.

    Returns:
        whether the settings were applied: ``False`` where the C library is not glibc
        (macOS, Windows, musl), which keep their own allocators' behaviour.
    """
    try:
        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version  # noqa: B018 (only glibc has it; its mallopt is the one meant)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(_M_MMAP_MAX, 0)) and bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD))
