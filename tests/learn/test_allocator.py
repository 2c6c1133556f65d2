"""glibc malloc settings of training (nfp.learn.allocator)."""

from __future__ import annotations

import os
import platform
import subprocess
import sys

import pytest

from nfp.app.loading import compose_config

GLIBC = platform.libc_ver()[0] == "glibc"

# A fresh process: how many bytes a 64-MB malloc adds to the mmapped regions
# (mallinfo2's hblkhd), before and after keep_freed_memory().
_PROBE = """
import ctypes
from nfp.learn.allocator import keep_freed_memory

class Info(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd",
                "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]

libc = ctypes.CDLL(None)
libc.mallinfo2.restype = Info
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]

def mmapped_by_64mb():
    before = libc.mallinfo2().hblkhd
    p = libc.malloc(64 << 20)
    grown = libc.mallinfo2().hblkhd - before
    libc.free(p)
    return grown

first = mmapped_by_64mb()
applied = keep_freed_memory()
print(first, applied, mmapped_by_64mb())
"""


@pytest.mark.skipif(not GLIBC, reason="the settings are glibc's; other C libraries are left alone")
def test_large_allocations_come_from_the_heap_once_freed_memory_is_kept():
    # glibc's defaults, whatever MALLOC_* tunables the calling shell sets
    env = {k: v for k, v in os.environ.items() if not k.startswith(("MALLOC_", "GLIBC_TUNABLES"))}
    out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                         check=True, env=env).stdout.split()
    first, applied, after = int(out[0]), out[1], int(out[2])
    assert first >= 64 << 20  # glibc's default: a fresh mmap, unmapped again on free
    assert applied == "True"
    assert after == 0  # from the heap, where freed memory stays for the next step


@pytest.mark.parametrize("keep", [True, False])
def test_training_keeps_freed_memory_unless_told_not_to(keep, monkeypatch):
    from nfp.app.tasks import train

    calls = []
    monkeypatch.setattr(train, "keep_freed_memory", lambda: calls.append(1) or True)
    cfg = compose_config(["task=train", f"train.keep_freed_memory={str(keep).lower()}"])
    train.configure_process(cfg.train)
    assert calls == ([1] if keep else [])
