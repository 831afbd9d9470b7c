"""One shared thread pool for loops over fixed blocks of large arrays.

numpy releases the interpreter lock inside its elementwise passes, gathers and einsums, so blocks of a few thousand
rows run side by side on the cores (the ARAP local step: 1.45x on two cores). The blocks never depend on the number
of threads, so neither do the results.
"""

from __future__ import annotations

import os

_POOL = []


def pool():
    """The shared pool (as many threads as cores, at most 4), or None on a single core."""
    if not _POOL:
        from concurrent.futures import ThreadPoolExecutor

        n = min(4, os.cpu_count() or 1)
        _POOL.append(ThreadPoolExecutor(max_workers=n, thread_name_prefix="dresser") if n > 1 else None)
    return _POOL[0]


def for_blocks(fn, starts):
    """``fn(start)`` for every start, on the shared pool when there are several (``fn`` writes its own slice)."""
    starts = list(starts)
    p = pool() if len(starts) > 1 else None
    if p is None:
        for s in starts:
            fn(s)
    else:
        for _ in p.map(fn, starts):
            pass
