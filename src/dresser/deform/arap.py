"""As-rigid-as-possible deformation of a tetrahedral cage with vertex constraints.

Energy (volume-weighted, per tet t with deformation gradient F_t)::

    E(X) = sum_t vol_t || F_t(X) - s R_t ||_F^2

with R_t a rotation (local step: polar decomposition of F_t, batched) and s a global scale: the similarity
scale between source and target constraints. With s the result is exact for rigid motions *and* uniform
scalings of the target (plain ARAP would resist the scaling). Global step: the normal equations
K X = s B(R) with K = sum_t vol_t G_t G_t^T the cage Laplacian, solved for the free vertices with a
Cholesky factorization of K_ff computed once, since the constrained vertices are the same for every target.

The starting point is the similarity fit of the constraints applied to the whole cage plus the harmonic
(Laplacian) extension of what the similarity leaves at the constraints: one solve with the same factor.
That is also the ``laplacian`` energy's answer (a fast preview).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..errors import ValidationError
from ..geometry.rigid_fit import similarity_fit
from .polar import det9, polar_rotations9
from .factor_process import factor_cage_system
from .sparse_cholesky import Cholesky


@dataclass(frozen=True, eq=False)
class ArapSolver:
    """Precomputed ARAP on a cage ``X0 (n, 3)``, ``T (t, 4)`` with vertices ``fixed (c,)`` constrained.

    Build with :meth:`build`; :meth:`solve` per target. Immutable and picklable-by-rebuild (the factor is
    rebuilt on unpickling, see :meth:`__reduce__`).
    """

    X0: np.ndarray
    T: np.ndarray
    fixed: np.ndarray
    free: np.ndarray
    vol: np.ndarray
    G: np.ndarray
    K_fc: sp.csr_matrix
    K_ff: sp.csc_matrix
    grad_op: sp.csr_matrix
    rhs_op: sp.csr_matrix
    factor: Cholesky = field(repr=False)

    @classmethod
    def build(cls, X0, T, fixed):
        X0 = np.asarray(X0, np.float64)
        T = np.asarray(T, np.int64)
        n = X0.shape[0]
        fixed = np.unique(np.asarray(fixed, np.int64))
        if fixed.size == 0:
            raise ValidationError("ARAP needs at least one constrained vertex")
        is_fixed = np.zeros(n, bool)
        is_fixed[fixed] = True
        free = np.flatnonzero(~is_fixed)
        P = X0[T]
        Dm = np.stack([P[:, 1] - P[:, 0], P[:, 2] - P[:, 0], P[:, 3] - P[:, 0]], axis=2)  # columns = edges
        vol = np.linalg.det(Dm) / 6.0
        if (vol <= 0).any():
            raise ValidationError(f"cage has {(vol <= 0).sum()} tets with non-positive volume")
        Bm = np.linalg.inv(Dm)  # rows: gradients of the barycentric coordinates 1..3
        G = np.concatenate([-Bm.sum(axis=1, keepdims=True), Bm], axis=1)  # (t, 4, 3) hat-function gradients
        Kt = vol[:, None, None] * np.einsum("tik,tjk->tij", G, G)
        rows = np.repeat(T, 4, axis=1).ravel()
        cols = np.tile(T, (1, 4)).ravel()
        K = sp.csr_matrix((Kt.ravel(), (rows, cols)), shape=(n, n))
        K_ff = K[free][:, free].tocsc()
        # factored first: in a child process (factor_process) it runs while the operators below are built
        factor = factor_cage_system(K_ff)
        K_fc = K[free][:, fixed].tocsr()
        # grad_op (3t, n): row j t + k gives column j of tet k's deformation gradient, F_k[:, j] = (grad_op X)[j t + k];
        # rhs_op (n, 3t) = its transpose weighted by the volumes: the global step's sum_t vol_t G_t R_t^T
        t = T.shape[0]
        rows = (np.arange(3)[:, None, None] * t + np.arange(t)[None, :, None]).repeat(4, axis=2)
        cols = np.broadcast_to(T[None], (3, t, 4))
        grad_op = sp.csr_matrix((G.transpose(2, 0, 1).ravel(), (rows.ravel(), cols.ravel())), shape=(3 * t, n))
        rhs_op = (grad_op.T @ sp.diags(np.tile(vol, 3))).tocsr()
        for a in (X0, T, fixed, free, vol, G):
            a.flags.writeable = False
        return cls(X0, T, fixed, free, vol, G, K_fc, K_ff, grad_op, rhs_op, factor)

    def __reduce__(self):
        return (ArapSolver.build, (self.X0, self.T, self.fixed))

    # ------------------------------------------------------------------------------------------------
    def gradients(self, X):
        """(t, 3, 3) deformation gradients F_t = sum_a x_a G_a^T of positions ``X (n, 3)``."""
        return np.ascontiguousarray(self.gradients9(X).T).reshape(-1, 3, 3)

    def gradients9(self, X):
        """Deformation gradients as nine rows of entries, ``(9, t)``, row ``3 i + j`` = entry (i, j)."""
        t = self.T.shape[0]
        Fc = self.grad_op @ np.asarray(X, np.float64)  # (3t, 3): [j t + k, i] = F_k[i, j]
        return np.ascontiguousarray(Fc.reshape(3, t, 3).transpose(2, 0, 1)).reshape(9, t)

    def inverted(self, X):
        """(t,) bool: tets with non-positive volume at positions ``X (n, 3)``."""
        return det9(self.gradients9(X)) <= 0

    def _rhs(self, R9, s):
        """s * sum_t vol_t G_t R_t^T scattered onto the cage vertices, for rotations ``R9 (9, t)``."""
        t = self.T.shape[0]
        Rc = np.ascontiguousarray(R9.reshape(3, 3, t).transpose(1, 2, 0)).reshape(3 * t, 3)  # [j t + k, i] = R_k[i, j]
        return s * (self.rhs_op @ Rc)

    def energy(self, X, s=1.0, R=None):
        """ARAP energy of ``X``, with the best rotations unless ``R (t, 3, 3)`` is given."""
        F = self.gradients9(X)
        R = polar_rotations9(F) if R is None else np.asarray(R, np.float64).reshape(-1, 9).T
        return self._energy9(F, R, s)

    def _energy9(self, F9, R9, s):
        D = F9 - s * R9
        return float(np.einsum("in,in,n->", D, D, self.vol))

    def _solve_free(self, rhs_f, Xc):
        return self.factor.solve(rhs_f - self.K_fc @ Xc)

    def initial(self, Xc):
        """Similarity fit of the constraints applied to the cage, plus the harmonic extension of the residual.

        Returns (X (n, 3), s, Q, t).
        """
        s, Q, t = similarity_fit(self.X0[self.fixed], Xc)
        Xs = s * self.X0 @ Q.T + t
        D_c = Xc - Xs[self.fixed]
        X = Xs.copy()
        X[self.fixed] = Xc
        if np.abs(D_c).max() > 0:
            X[self.free] += self._solve_free(np.zeros((self.free.size, 3)), D_c)
        return X, s, Q, t

    def solve(self, Xc, *, iterations=20, tol=1e-4, energy="arap", callback=None):
        """Deform the cage so the constrained vertices sit at ``Xc (c, 3)``.

        Parameters
        ----------
        Xc : (c, 3) float64
            Target positions of ``self.fixed``, in that order.
        iterations : int
            Maximum local-global iterations (ARAP).
        tol : float
            Stop when the relative energy change falls below this.
        energy : {'arap', 'laplacian'}

        Returns
        -------
        X : (n, 3) float64
        info : dict
            iterations, energies (per iteration), final_energy, scale, inverted_tets.
        """
        Xc = np.asarray(Xc, np.float64)
        if not tol >= 0 or iterations < 0:
            raise ValidationError(f"iterations must be >= 0 and tol >= 0, got {iterations} and {tol}")
        if Xc.shape != (self.fixed.size, 3):
            raise ValidationError(f"constraints have shape {Xc.shape}, expected ({self.fixed.size}, 3)")
        X, s, Q, t = self.initial(Xc)
        energies = []
        done = 0
        from ..kernels import arap as kernels

        compiled = kernels.local_step is not None  # one pass per tet (dresser.kernels.arap)
        if energy == "arap":
            prev = None
            for it in range(iterations):
                if compiled:
                    R, e = kernels.local_step(self, X, s)
                else:
                    F = self.gradients9(X)
                    R = polar_rotations9(F)
                    e = self._energy9(F, R, s)
                energies.append(e)
                # converged: relative change below tol, or an energy at rounding level (similarity targets)
                if e <= 1e-24 * s * s * self.vol.sum() or (prev is not None and abs(prev - e) <= tol * prev):
                    break
                prev = e
                rhs = kernels.rhs(self, R, s) if compiled else self._rhs(R, s)
                X[self.free] = self._solve_free(rhs[self.free], Xc)
                done = it + 1
                if callback is not None:
                    callback(it, e)
        elif energy != "laplacian":
            raise ValidationError(f"unknown energy {energy!r}; use 'arap' or 'laplacian'")
        F = self.gradients9(X)
        if energy == "arap" and compiled:
            final = kernels.local_step(self, X, s)[1]
        else:
            final = self._energy9(F, polar_rotations9(F), s)
        det = det9(F)
        info = {"iterations": done, "energies": energies, "final_energy": final, "scale": s,
                "inverted_tets": int((det <= 0).sum())}
        return X, info
