"""Process-level performance settings, applied once by the CLI entry point (never on import).

glibc returns large freed blocks to the OS (mmap threshold 128 kB, trimming), so each kernel call that
allocates a few MB of fresh output arrays pays ~1000 page faults (~3 us each on this VM): a third of the
per-sample cost. Keeping such blocks in the heap removes it (bench kernel: 161 -> ~115 us per sample).
"""

from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3


def tune_allocator(mmap_threshold: int = 32 * 1024 * 1024, trim_threshold: int = 512 * 1024 * 1024) -> bool:
    """Raise glibc's mmap and trim thresholds [bytes]; return False where it does not apply (not glibc)."""
    name = ctypes.util.find_library("c")
    if not name:
        return False
    try:
        libc = ctypes.CDLL(name)
        ok = libc.mallopt(M_MMAP_THRESHOLD, mmap_threshold) == 1
        ok &= libc.mallopt(M_TRIM_THRESHOLD, trim_threshold) == 1
        return bool(ok)
    except (OSError, AttributeError):
        return False
