"""Kernels of Anderson acceleration (:class:`dresser.garment.shape._Anderson`): the residual, the history's new
differences with every dot product the normal equations need, and the combination, one pass over the state each
(the numpy form makes a temporary per difference and a pass per dot product and per history term)."""

from __future__ import annotations

import numpy as np

from . import available, njit


@njit
def residual(s, g, f):
    """f = g - s; returns |f|^2."""
    acc = 0.0
    for j in range(s.size):
        v = g[j] - s[j]
        f[j] = v
        acc += v * v
    return acc


@njit
def push(f, g, prev_f, prev_g, dF, dG, slot, rows, M_col, rhs):
    """dF[slot] = f - prev_f, dG[slot] = g - prev_g, then prev_f = f, prev_g = g; M_col[i] = dF[rows[i]] . dF[slot]
    and rhs[i] = dF[rows[i]] . f for every history row (``rows``, the new slot among them)."""
    n = rows.size
    M_col[:] = 0.0
    rhs[:] = 0.0
    for j in range(f.size):
        df = f[j] - prev_f[j]
        dF[slot, j] = df
        dG[slot, j] = g[j] - prev_g[j]
        prev_f[j] = f[j]
        prev_g[j] = g[j]
        fj = f[j]
        for i in range(n):
            c = dF[rows[i], j]
            M_col[i] += c * df
            rhs[i] += c * fj


@njit
def combine(g, dG, rows, gamma, out):
    """out = g - sum_i gamma_i dG[rows[i]]."""
    n = rows.size
    for j in range(g.size):
        v = g[j]
        for i in range(n):
            v -= gamma[i] * dG[rows[i], j]
        out[j] = v


def _np_residual(s, g, f):
    np.subtract(g, s, out=f)
    return float(f @ f)


def _np_push(f, g, prev_f, prev_g, dF, dG, slot, rows, M_col, rhs):
    np.subtract(f, prev_f, out=dF[slot])
    np.subtract(g, prev_g, out=dG[slot])
    prev_f[:] = f
    prev_g[:] = g
    H = dF[rows]
    M_col[:] = H @ dF[slot]
    rhs[:] = H @ f


def _np_combine(g, dG, rows, gamma, out):
    out[:] = g - gamma @ dG[rows]


if not available():
    residual, push, combine = _np_residual, _np_push, _np_combine
