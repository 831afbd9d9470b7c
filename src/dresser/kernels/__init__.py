"""Compiled kernels (numba) for the loops numpy cannot fuse.

numpy runs a per-element formula as a chain of whole-array passes (gather, multiply, reduce, scatter), each writing
a temporary as large as the input. A kernel here runs the same formula once per element, in registers. Kernels are
serial (deterministic: the same sums in the same order on every run) and release the interpreter lock, so the
callers' thread pool runs two of them side by side. They are compiled on first use and cached beside the source
(``cache=True``; numba falls back to a per-user cache directory where that is not writable, ``NUMBA_CACHE_DIR`` names
another, and with no writable place at all they compile once per process), so only the first run after an install
pays the compilation; every process that uses one pays numba's start and the load of each kernel signature from the
cache (what these cost: docs/design.md, "What is measured").

numba is imported lazily by the modules that use kernels, never by ``import dresser``. Where numba cannot be
imported (a platform or Python without its wheels) or ``DRESSER_KERNELS=0`` is set, every kernel module binds the
same names to numpy versions with the same arguments and results (tested against each other): slower, never
missing.
"""

from __future__ import annotations


_AVAILABLE = []


def available():
    """Whether the compiled kernels run here (numba importable and not switched off by ``DRESSER_KERNELS=0``);
    decided once per process."""
    if not _AVAILABLE:
        import os

        ok = os.environ.get("DRESSER_KERNELS", "1") != "0"
        if ok:
            try:
                import numba  # noqa: F401
            except ImportError:
                ok = False
        _AVAILABLE.append(ok)
    return _AVAILABLE[0]


def njit(fn):
    """``numba.njit`` the way every kernel here is compiled: cached, GIL released, numpy's error model (a
    division by zero gives inf or nan as numpy would, never an exception), no fast-math (bit-stable results)."""
    if not available():
        return fn  # the module rebinds the name to its numpy version
    import numba

    try:
        return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)
    except RuntimeError:  # no cache location writable here (numba: "no locator available"): compile per process
        return numba.njit(cache=False, nogil=True, error_model="numpy")(fn)


