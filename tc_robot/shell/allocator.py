"""glibc's allocator told to keep the memory the planner frees, rather than hand it back each time.

A V̄ recompute makes and drops numpy temporaries of up to a few MB in rapid succession. By default
glibc serves blocks that large with fresh mmaps, and trims the heap's free top back to the kernel,
so every recompute page-faults the same memory in again: on a 300 x 300 grid that is a third of
its time (`tc-robot bench planner`: 200-259 ms, 123-138 ms with this). With the thresholds raised
the heap keeps what it had. The peak is the same (the process's peak RSS on that bench stays
104 MB); the memory is only not given back between peaks.
"""

from __future__ import annotations

import ctypes
import os

# mallopt(3) parameters (malloc.h).
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_BYTES = 64 << 20  # blocks below this come from the heap
TRIM_THRESHOLD_BYTES = 256 << 20  # free heap top kept up to this


def user_chose_allocator(env: dict[str, str] | None = None) -> bool:
    """The operator set glibc's malloc tunables (environment): theirs stand."""
    env = os.environ if env is None else env
    return any(k in env for k in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")) or (
        "glibc.malloc." in env.get("GLIBC_TUNABLES", "")
    )


def keep_freed_memory(env: dict[str, str] | None = None) -> bool:
    """Raise glibc's mmap and trim thresholds; True if done (False: not glibc, or the operator's
    own tunables are set)."""
    if user_chose_allocator(env):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # not glibc (musl, macOS): nothing to tune
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    ok = mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) == 1
    return mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES) == 1 and ok
