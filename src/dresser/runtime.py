"""Process-level settings for dresser's own processes (the command line and the batch's workers).

glibc serves every allocation above 32 MB (a 3.2M-point groom's arrays are 77 MB each) with a fresh ``mmap`` and
returns it to the kernel on ``free``, so each such numpy temporary is page-faulted and zeroed again by the kernel:
measured on a 100k-strand groom, 2.7 s of the 4.3 s of system time of one ``dresser hair`` run. :func:`tune_allocator`
makes the process keep freed memory for reuse instead (no ``mmap`` for large blocks, no trimming of the heap), which
leaves the peak resident memory where it was and the results unchanged. It is called by the command line, never by
``import dresser``: a library user's process keeps its own allocator settings.
"""

from __future__ import annotations

import sys

_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4
_DONE = []


def tune_allocator():
    """Keep freed large blocks in the process for reuse (glibc on Linux; elsewhere nothing happens).

    Returns whether the settings were applied. Idempotent; ``DRESSER_TUNE_ALLOCATOR=0`` switches it off."""
    if _DONE:
        return _DONE[0]
    ok = False
    import os

    if sys.platform.startswith("linux") and os.environ.get("DRESSER_TUNE_ALLOCATOR", "1") != "0":
        try:
            import ctypes

            libc = ctypes.CDLL(None)
            mallopt = libc.mallopt
            mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
            mallopt.restype = ctypes.c_int
            # mallopt returns 1 on success; both or neither (a C library without them, musl: no attribute)
            ok = bool(mallopt(_M_MMAP_MAX, 0)) and bool(mallopt(_M_TRIM_THRESHOLD, 2**31 - 1))
        except (OSError, AttributeError):
            ok = False
    _DONE.append(ok)
    return ok
