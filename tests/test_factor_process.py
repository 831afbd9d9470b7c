"""The cage system factored in a child process (dresser.deform.factor_process): the same solves, bit for bit, as in
process, and the same when the child cannot start or dies."""

import sys

import numpy as np
import pytest
import scipy.sparse as sp

from dresser.deform import factor_process as fp
from dresser.deform.sparse_cholesky import Cholesky

pytest.importorskip("cholespy", reason="the child factors with cholespy")


def _system(n=30, seed=0):
    """A 3D grid Laplacian plus a small diagonal (n^3 unknowns): the shape of a cage system."""
    one = sp.diags([-np.ones(n - 1), 2 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1])
    eye = sp.identity(n)
    L = sp.kron(sp.kron(one, eye), eye) + sp.kron(sp.kron(eye, one), eye) + sp.kron(sp.kron(eye, eye), one)
    rng = np.random.default_rng(seed)
    return (L + sp.diags(rng.uniform(0.01, 0.1, n ** 3))).tocsc(), rng.normal(size=(n ** 3, 3))


def test_the_child_solves_bit_for_bit_as_in_process():
    A, B = _system()
    here, child = Cholesky(A), fp.ChildCholesky(A)
    for rhs in (B, B[:, 0], 2 * B):  # several solves, one column and three
        assert np.array_equal(child.solve(rhs), here.solve(rhs))
    assert child._local is None and child._ready  # answered by the child, not by the fallback


def test_a_child_that_cannot_start_or_dies_leaves_the_solve_to_this_process(monkeypatch):
    A, B = _system(12)
    expected = Cholesky(A).solve(B)
    monkeypatch.setattr(sys, "executable", "/nonexistent/python")
    assert np.array_equal(fp.ChildCholesky(A).solve(B), expected)
    monkeypatch.undo()
    child = fp.ChildCholesky(A)
    assert np.array_equal(child.solve(B), expected)
    child._proc.kill()
    child._proc.wait()
    assert np.array_equal(child.solve(B), expected)  # the pipe is gone: factored here, the same numbers
    assert child._local is not None


def test_only_asked_for_and_on_several_cores(monkeypatch):
    A, _ = _system(5)
    monkeypatch.setattr(fp, "_ENABLED", [])
    assert type(fp.factor_cage_system(A)) is Cholesky
    monkeypatch.setattr(fp, "_ENABLED", [True])
    monkeypatch.setattr(fp.os, "cpu_count", lambda: 1)
    assert type(fp.factor_cage_system(A)) is Cholesky
    monkeypatch.setattr(fp.os, "cpu_count", lambda: 2)
    assert isinstance(fp.factor_cage_system(A), fp.ChildCholesky)
