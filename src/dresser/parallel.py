"""How a dresser process uses the machine: one shared thread pool for loops over fixed blocks of large arrays, and
the page size of numpy's large arrays (:func:`small_pages`).

numpy releases the interpreter lock inside its elementwise passes, gathers and einsums, so blocks of a few thousand
rows run side by side on the cores. The blocks never depend on the number of threads, so neither do the results.
"""

from __future__ import annotations

import os

_POOL = []

#: numpy's switch for transparent huge pages (read once, when numpy is imported)
HUGEPAGE_VARIABLE = "NUMPY_MADVISE_HUGEPAGE"


def small_pages():
    """Give numpy's large arrays ordinary 4 KiB pages in this process and the workers it starts, unless the user
    chose (``NUMPY_MADVISE_HUGEPAGE`` set, 1 for huge pages). Returns whether this call changed anything.

    numpy asks Linux for 2 MiB pages (``madvise``) for arrays of 4 MiB and more. A whole free 2 MiB block is exactly
    what a virtual machine with free page reporting has handed back to its host, so every such page is faulted in
    afresh from the host, while 4 KiB pages come from memory the guest still holds; dresser's large arrays are
    streamed, not searched at random, so they gain little from huge pages (docs/design.md, "What is measured").
    Called by the command line only: a library leaves its host process's settings alone (set the variable to 0
    there to the same effect)."""
    if HUGEPAGE_VARIABLE in os.environ:
        return False
    os.environ[HUGEPAGE_VARIABLE] = "0"  # processes started from here (batch workers, Ray's) read it on importing numpy
    import numpy

    setter = getattr(_multiarray(numpy), "_set_madvise_hugepage", None)
    if setter is None:  # a numpy without the switch: nothing to change
        return False
    setter(False)
    return True


def _multiarray(numpy):
    """numpy's ``multiarray`` module: ``numpy._core.multiarray`` (numpy 2) or ``numpy.core.multiarray`` (numpy 1, where
    ``numpy._core`` is an empty stub once anything has imported it); None when neither is there."""
    for name in ("_core", "core"):
        module = getattr(getattr(numpy, name, None), "multiarray", None)
        if module is not None:
            return module
    return None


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
