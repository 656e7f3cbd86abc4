"""Process-level performance settings, applied once by the CLI entry point (never on import).

BLAS threads (:func:`single_threaded_blas`): OpenBLAS's worker threads busy-wait after each call, so with the
exact Hessian's two CasADi threads (:mod:`pipeline.sip.second_order`) the small numpy products in between leave two
spinning OpenBLAS threads on a 2-core machine, which nearly doubled the kernel Hessian's time. Every matrix this
code hands to BLAS is small; one thread loses nothing (MUMPS's factorizations included).

glibc returns large freed blocks to the OS (mmap threshold 128 kB, trimming), so each kernel call that
allocates a few MB of fresh output arrays pays about a thousand page faults: a third of the per-sample cost.
Keeping such blocks in the heap removes it (``mcsip bench kernel``; figures in docs/decisions.md).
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


def single_threaded_blas() -> None:
    """One OpenBLAS thread (numpy's, and CasADi's for MUMPS), unless the user set ``OPENBLAS_NUM_THREADS``. Must
    run before numpy is imported (OpenBLAS reads it when it loads)."""
    import os

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
