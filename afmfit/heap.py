"""glibc's heap in the ``afmfit fit`` process: freed memory kept for reuse, not unmapped.

The batched fits allocate and free many arrays of a few hundred kB (a batch's stacked points
and the table's per-point coefficients). glibc's malloc serves those above its mmap
threshold with fresh mappings and returns the top of the heap to the system beyond its trim
threshold, so the next batch faults the same memory in again. benchmarks/fit_speed.py (part
2) runs both: the 1000 simulated CSV curves with ``--jobs 2`` had a median 217 658 minor page
faults and 0.72 s of system time with glibc's thresholds, 42 640 and 0.27 s with these
(``benchmarks/results/fit_speed.txt``). Each process keeps at most :data:`TRIM_THRESHOLD` of
freed memory; a streamed 1024-curve force map's peak was 73 MB with these thresholds and
72 MB with glibc's in the same run (benchmarks/force_map.py, path "glibc"). Only the command
line calls :func:`keep_freed_memory` (a library does not retune its host process's
allocator); its worker processes are forked from it and inherit the setting.
"""

from __future__ import annotations

import os
import sys

__all__ = ["keep_freed_memory"]

#: mallopt parameters (glibc's malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
#: allocations up to this many bytes come from the heap (glibc's default starts at 128 kB)
MMAP_THRESHOLD = 4 * 2 ** 20
#: the top of the heap is returned to the system only beyond this many free bytes
TRIM_THRESHOLD = 32 * 2 ** 20
#: a user's own malloc settings (glibc reads them at start-up) take precedence
_USER_SETTINGS = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_",
                  "GLIBC_TUNABLES")


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds for this process (and the processes it forks
    later). Returns whether they were set: False off Linux/glibc, when the user set malloc
    tunables in the environment, or when glibc refuses."""
    if not sys.platform.startswith("linux") or any(v in os.environ for v in _USER_SETTINGS):
        return False
    try:
        if not os.confstr("CS_GNU_LIBC_VERSION"):
            return False
        import ctypes

        mallopt = ctypes.CDLL(None).mallopt
    except (ValueError, OSError, AttributeError, ImportError):  # not glibc (e.g. musl)
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(
        mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
