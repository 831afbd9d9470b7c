"""The cage system's Cholesky factorization in a child process, so that it runs beside this one.

cholespy holds the interpreter lock while it factors, so in a thread it stops every other Python thread of the
process: the bind's source queries beside it, a saved binding's decoding. A child interpreter with only numpy and
cholespy, started on the other core, factors the same matrix with the same library, then answers solves over its
pipes: the same factorization and the same solves, bit for bit (tested), for a copy of the right-hand sides and
solutions per solve.

Data flow::

    ChildCholesky(A)      starts ``python -c _CHILD``; a writer thread sends n, nnz and A's COO arrays (exactly the
                          arrays :class:`Cholesky` passes to cholespy, in its order) and returns at once
    child                 imports numpy and cholespy, factors, says "R", then for each request: r, the (n, r) right-
                          hand side; answers the (n, r) solution; ends at the end of its input
    solve(B)              waits for "R" the first time; sends B, reads X
    fallback              a child that cannot start, fails or dies: the same factorization in process (Cholesky), so
                          a run never depends on the child, only its speed does

Used for the hair's ARAP system when ``dresser hair`` asks for it (:func:`use_child_processes`, which also starts one
child at once, so that its start overlaps this process's imports and reading; a library call keeps the factorization
in its own process unless it asks too), on two cores or more.
"""

from __future__ import annotations

import atexit
import logging
import os
import struct
import subprocess
import sys
import threading
import weakref

import numpy as np
import scipy.sparse as sp

from .sparse_cholesky import Cholesky

_log = logging.getLogger(__name__)

#: the child's program: numpy and cholespy only (no dresser: its imports would take as long as the factorization)
_CHILD = r"""
import struct, sys
import numpy as np
from cholespy import CholeskySolverD, MatrixType

inp, out = sys.stdin.buffer, sys.stdout.buffer


def read(size):
    buf = bytearray(size)
    view, got = memoryview(buf), 0
    while got < size:
        k = inp.readinto(view[got:])
        if not k:
            sys.exit(0)
        got += k
    return buf


n, nnz = struct.unpack("<qq", read(16))
rows = np.frombuffer(read(4 * nnz), np.int32)
cols = np.frombuffer(read(4 * nnz), np.int32)
data = np.frombuffer(read(8 * nnz), np.float64)
solver = CholeskySolverD(n, rows, cols, data, MatrixType.COO)
out.write(b"R")
out.flush()
while True:
    (r,) = struct.unpack("<q", read(8))
    B = np.frombuffer(read(8 * n * r), np.float64).reshape(n, r)
    X = np.zeros((n, r))
    solver.solve(np.ascontiguousarray(B), X)
    out.write(memoryview(X).cast("B"))
    out.flush()
"""

_ENABLED = []
_SPARE = []  # a child started ahead, waiting for its matrix


def use_child_processes(on=True, *, start=False):
    """Factor the hair's cage systems in child processes from now on in this process (``dresser hair`` does).
    ``start``: start one child now, so that its interpreter starts beside this one's imports and reading, and the
    first factorization begins as soon as its matrix is known."""
    _ENABLED[:] = [bool(on)]
    if on and start and not _SPARE and _can_run():
        proc = _start_child()
        if proc is not None:
            _SPARE.append(proc)
            atexit.register(_close_spares)


def factor_cage_system(A):
    """The factorization of a cage system ``A`` (symmetric positive definite): in a child process where that was
    asked for and can run beside this one (two cores, cholespy here), else :class:`Cholesky` in this process."""
    if _ENABLED and _ENABLED[0] and _can_run():
        return ChildCholesky(A)
    return Cholesky(A)


def _can_run():
    """Two cores or more, cholespy, and an interpreter to start (a frozen application's executable is not one)."""
    return (os.cpu_count() or 1) > 1 and bool(sys.executable) and not getattr(sys, "frozen", False) and _has_cholespy()


def _has_cholespy():
    try:
        import cholespy  # noqa: F401 (only whether it is there)
    except ImportError:
        return False
    return True


class ChildCholesky(Cholesky):
    """:class:`Cholesky` of ``A`` factored in a child process (see module docstring); the same interface, results
    and saved form (its matrix)."""

    def __init__(self, A):
        A = sp.csc_matrix(A)
        self._matrix = A
        self.n = A.shape[0]
        self.backend = "cholespy (child process)"
        self._local = None  # the in-process factorization, made once the child is given up
        self._ready = False
        self._lock = threading.Lock()
        C = A.tocoo()  # the arrays and order Cholesky gives cholespy
        parts = [struct.pack("<qq", self.n, C.nnz), C.row.astype(np.int32), C.col.astype(np.int32),
                 C.data.astype(np.float64)]
        self._proc = _SPARE.pop() if _SPARE else _start_child()  # None: no child (started, or any more)
        if self._proc is None:
            return
        self._closer = weakref.finalize(self, _close, self._proc)
        # the matrix goes down the pipe on a thread (writes release the interpreter lock): the child reads it only once
        # it has started, and this thread goes on meanwhile
        self._sent = threading.Thread(target=_send, args=(self._proc, parts), daemon=True,
                                      name="dresser-factor-send")
        self._sent.start()

    def solve(self, B):
        B = np.asarray(B, dtype=np.float64)
        vec = B.ndim == 1
        B2 = np.ascontiguousarray(B.reshape(self.n, -1))
        with self._lock:
            X = self._child_solve(B2) if self._proc is not None else None
            if X is None:
                X = self._in_process().solve(B2)
        return X.reshape(-1) if vec else X

    def _child_solve(self, B2):
        proc = self._proc
        try:
            if not self._ready:
                self._sent.join()
                if _read(proc.stdout, 1) != b"R":
                    raise OSError("the child said something else than ready")
                self._ready = True
            proc.stdin.write(struct.pack("<q", B2.shape[1]))
            proc.stdin.write(memoryview(B2).cast("B"))
            X = np.frombuffer(_read(proc.stdout, 8 * B2.size), np.float64).reshape(B2.shape)
        except (OSError, ValueError) as e:
            _log.debug("factorization child gone (%s): factoring here", e)
            self._closer()
            self._proc = None
            return None
        return X

    def _in_process(self):
        if self._local is None:
            self._local = Cholesky(self._matrix)
        return self._local


def _start_child():
    """A child running :data:`_CHILD`, or None where it cannot be started (then the factorization is done here)."""
    try:
        return subprocess.Popen([sys.executable, "-c", _CHILD], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL, bufsize=0)
    except OSError as e:
        _log.debug("factorization child not started (%s): factoring here", e)
        return None


def _close_spares():
    while _SPARE:
        _close(_SPARE.pop())


def _send(proc, parts):
    try:
        for p in parts:
            proc.stdin.write(memoryview(np.ascontiguousarray(p)).cast("B") if isinstance(p, np.ndarray) else p)
    except (OSError, ValueError):  # the child is gone: the first solve finds out and factors here
        pass


def _read(stream, size):
    """Exactly ``size`` bytes from ``stream`` (a writable buffer); OSError at its end before that."""
    buf = bytearray(size)
    view, got = memoryview(buf), 0
    while got < size:
        k = stream.readinto(view[got:])
        if not k:
            raise OSError(f"the child's output ended after {got} of {size} bytes")
        got += k
    return buf


def _close(proc):
    """End the child and reap it. It holds nothing worth a graceful end (a factor, or a start under way), so it is
    killed rather than waited for: a run that ends early does not wait for a child still importing numpy."""
    for f in (proc.stdin, proc.stdout):
        try:
            f.close()
        except OSError:
            pass
    if proc.poll() is None:
        proc.kill()
    proc.wait()
