"""Keep glibc from returning freed heap memory to the OS between numpy temporaries.

The core works on whole records: each vectorised step allocates and frees arrays of
hundreds of kB. With glibc's default thresholds the top of the heap is trimmed after
such frees and the next allocation faults its pages in again; on this machine that made
the attitude step 4x slower (8.8 ms instead of 1.8 ms for 60 000 samples). Raising the
trim and mmap thresholds (mallopt) keeps those pages mapped. Called by the command line
entry points and the nodes; a no-op where glibc is not the C library.
"""
from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
TRIM_THRESHOLD_BYTES = 256 * 1024 * 1024
MMAP_THRESHOLD_BYTES = 32 * 1024 * 1024   # glibc's maximum for the dynamic threshold

_tuned = False


def tune_allocator() -> bool:
    """Raise glibc's trim and mmap thresholds once; True if it took effect."""
    global _tuned
    if _tuned:
        return True
    name = ctypes.util.find_library('c')
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    _tuned = bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)) and \
        bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES))
    return _tuned
