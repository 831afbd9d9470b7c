"""Step 2 of Brouet et al. 2012: design preservation by local-global optimization.

Unknowns: the garment vertices and, per triangle, a fourth vertex (as in deformation transfer), so the frame
P~_t = (p~4 - p~1, p~4 - p~2, p~4 - p~3) is linear in them. With P_t the same frame on the source garment
(p4 = p1 + n_t sqrt(|e1 x e2|), n_t the source normal), D_t = P~_t P_t^-1 is the triangle's deformation gradient and

    E = sum_t a_t |D_t - T_t|^2                                   E_shape
      + sum_p alpha_p (<p~ - p^, d_b>^2 + <p~ - p^, d_t>^2)      E_rl   (p^ the step-1 position)
      + beta sum_{p in tight} <p~ - p^, d_q>^2                    E_fit

Local step: T_t = (I - n n^T) D_t + s_t n n^T, the current gradient projected onto the plane of the *source* normal
n_t (p' = p~ - <p~, n> n) plus the normal kept, scaled by the triangle's area change: a normal-preserving in-plane
transform. Global step: one sparse solve. The fourth vertices are eliminated exactly first (each appears in one
triangle's term only), so the shape term is a k x k stiffness L acting on x, y and z alike. E_rl and E_fit add a 3x3
block B_p per vertex that depends on the *target* directions and couples the coordinates; instead of factoring the
3k x 3k matrix L (x) I + B per target, the binding factors the k x k matrix L + diag(b) once, b_p = trace(B_p) / 3
(which does not depend on the directions: d_b, d_t, d_q are unit vectors), and every global step solves
(L + diag b) x_new = rhs + (b_p I - B_p) x_old for the three coordinates at once. Its fixed point is the exact minimizer
of the target's quadratic problem; the lag converges fast because B is a small part of the system (measured: the
results match the per-target factorization to a small fraction of the margin, see tests), and it rides along the
local-global iterations at no extra cost. Constraint <p~ - p^_m, d_q> >= eps: after every global step violating vertices are
projected onto the half-space along d_q (projection inside the loop keeps one factorization; an active set would
refactor whenever the set changes). d_b is the reference bone's direction, d_q = unit(p^_m - p^_b) the offset direction,
d_t = d_b x d_q normalized.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..deform.sparse_cholesky import Cholesky


def _frames(V, F, n):
    P = V[F]
    area2 = np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
    p4 = P[:, 0] + n * np.sqrt(area2)[:, None]
    M = np.stack([p4 - P[:, 0], p4 - P[:, 1], p4 - P[:, 2]], axis=2)  # columns
    return M, area2


def _unit(v):
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return v / np.maximum(n, 1e-300)


class ShapeSystem:
    """The target-independent part of step 2 for one garment: frames, the eliminated shape stiffness and its
    factorization (built once per binding and per weights; :meth:`solve` per target)."""

    def __init__(self, src_V, F, *, tight=None, w_rl=0.05, w_fit=10.0):
        k = src_V.shape[0]
        m = F.shape[0]
        self.k, self.F, self.w_rl, self.w_fit = k, F, w_rl, w_fit
        P = src_V[F]
        self.n_src = _unit(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]))
        M, self.area2 = _frames(src_V, F, self.n_src)
        Minv = np.linalg.inv(M)
        # D_t = sum_a x_a g_a^T over the 4 nodes (3 vertices, then the 4th vertex, index k + t)
        g = np.empty((m, 4, 3))
        g[:, :3, :] = -Minv  # row j of M^-1 multiplies -(p~_j)
        g[:, 3, :] = Minv.sum(axis=1)
        self.g = g
        a = 0.5 * self.area2
        self.a = a
        Kt = a[:, None, None] * np.einsum("tik,tjk->tij", g, g)
        # the fourth vertex of a triangle appears in that triangle's term only: eliminate it (Schur complement)
        self.k44 = Kt[:, 3, 3]
        self.k34 = Kt[:, :3, 3]
        Kr = Kt[:, :3, :3] - np.einsum("ti,tj->tij", self.k34, self.k34) / self.k44[:, None, None]
        L = sp.csr_matrix((Kr.ravel(), (np.repeat(F, 3, axis=1).ravel(), np.tile(F, (1, 3)).ravel())), shape=(k, k))
        self.vert_area = np.bincount(F.ravel(), weights=np.repeat(a / 3.0, 3), minlength=k)
        self.is_tight = np.zeros(k, bool)
        if tight is not None and len(tight):
            self.is_tight[np.asarray(tight)] = True
        # trace(B_p) / 3: E_rl has two unit directions, E_fit one
        self.b = self.vert_area * (2.0 * w_rl + w_fit * self.is_tight) / 3.0
        # a tiny regularization pins the (otherwise free) translation of pieces with no E_rl (degenerate d_b)
        self.reg = 1e-9 * float(a.mean())
        self.L = L
        self.chol = Cholesky(L + sp.diags(self.b + self.reg))
        # the shape term's right-hand side per global step is G_t T_t^T (three vertices, fourth eliminated) and the
        # fourth vertex is recovered from a_t T_t g_4
        ratio = self.k34 / self.k44[:, None]
        G = a[:, None, None] * (g[:, :3, :] - ratio[:, :, None] * g[:, 3:4, :])
        self.ag4 = a[:, None] * g[:, 3, :]
        # the per-triangle products as sparse matrices over the vertices (t x k and k x t)
        rows = np.repeat(np.arange(m), 3)
        cols = F.ravel()

        def tk(values):
            return sp.csr_matrix((values.ravel(), (rows, cols)), shape=(m, k))

        self.S3 = [tk(g[:, :3, j]) for j in range(3)]
        self.GT = [tk(G[:, :, j]).T.tocsr() for j in range(3)]
        self.K34 = tk(self.k34)
        one = np.ones(m)
        self.E1 = sp.csr_matrix((np.concatenate([one, -one]), (np.tile(np.arange(m), 2), np.concatenate([F[:, 1], F[:, 0]]))),
                                shape=(m, k))
        self.E2 = sp.csr_matrix((np.concatenate([one, -one]), (np.tile(np.arange(m), 2), np.concatenate([F[:, 2], F[:, 0]]))),
                                shape=(m, k))

    def blocks(self, d_b, d_q):
        """Per-vertex 3x3 blocks B_p of E_rl + E_fit for the target directions."""
        d_t = _unit(np.cross(d_b, d_q))
        B = self.w_rl * self.vert_area[:, None, None] * (np.einsum("ki,kj->kij", d_b, d_b)
                                                         + np.einsum("ki,kj->kij", d_t, d_t))
        t = self.is_tight
        if t.any():
            B[t] += self.w_fit * self.vert_area[t, None, None] * np.einsum("ki,kj->kij", d_q[t], d_q[t])
        return B

    def _constrained_factor(self, contacts, rows, w):
        """Cholesky of L + diag(b) + sum over ``rows`` of w_r a_r a_r^T (the active contact rows' penalties)."""
        base = self.L + sp.diags(self.b + self.reg)
        if rows.size == 0:
            return self.chol
        S, C = contacts.slots[rows], contacts.coef[rows] * np.sqrt(w[rows])[:, None]
        I = np.repeat(S, 4, axis=1).ravel()
        J = np.tile(S, (1, 4)).ravel()
        vals = (C[:, :, None] * C[:, None, :]).ravel()
        keep = vals != 0
        P = sp.csr_matrix((vals[keep], (I[keep], J[keep])), shape=(self.k, self.k))
        return Cholesky(base + P)

    def solve(self, step1, p_m, d_b, d_q, *, margin=0.0, iterations=10, tol=1e-5, inside=None, push=None,
              contacts=None, rho=10.0, refactors=4):
        """Minimize E_shape + E_rl + E_fit from the step-1 result ``step1 (k, 3)`` (see module docstring).

        Without ``contacts``: <x - p_m, d_q> >= eps is projected after each global step, and ``inside(x) -> (k,)
        bool`` / ``push(x, idx)`` keep vertices out of the real skin half-way and at the end. With ``contacts``
        (:class:`~dresser.garment.contact.Contacts`), every violated contact row joins an active set whose rows are
        penalties in the global matrix (weight ``rho`` x the shape stiffness of their vertices) pulling toward
        their feasible values, with ADMM's scaled dual so an active row is met exactly at convergence; the matrix
        is refactored when rows join (at most ``refactors`` times). Returns (V (k, 3), energies, info).
        """
        k, F, g, a = self.k, self.F, self.g, self.a
        B = self.blocks(d_b, d_q)
        rhs_fixed = np.einsum("kij,kj->ki", B, step1)  # B p^
        lag = self.b[:, None, None] * np.eye(3)[None] - B  # (b I - B): moved to the right-hand side
        x = np.zeros((k + F.shape[0], 3))
        x[:k] = step1
        # initial 4th vertices from the step-1 triangles
        Q = step1[F]
        c = np.cross(Q[:, 1] - Q[:, 0], Q[:, 2] - Q[:, 0])
        x[k:] = Q[:, 0] + _unit(c) * np.sqrt(np.linalg.norm(c, axis=1))[:, None]
        n = self.n_src
        x4 = x[k:]
        energies = []
        prev = None
        chol = self.chol
        info = {"refactors": 0, "active_rows": 0}
        if contacts is not None:
            w_rows = rho * contacts.weights(self.L.diagonal())
            skin_checks = {0, iterations // 3, (2 * iterations) // 3, iterations - 1}
            contacts.check_skin(step1)
            active = np.flatnonzero(contacts.violated(step1, 1e-3 * margin))
            q = contacts.values(step1, active)
            z = contacts.project(step1, active, q)
            u = np.zeros_like(z)
            chol = self._constrained_factor(contacts, active, w_rows)
            info["refactors"] += 1
        for it in range(iterations):
            X = x[:k]
            # D_t = sum_a x_a g_a^T, column by column: D[:, :, j] = S_j x + x4 g_4j (sparse products, no gathers)
            D = [self.S3[j] @ X + x4 * g[:, 3, j, None] for j in range(3)]
            area_now = np.linalg.norm(np.cross(self.E1 @ X, self.E2 @ X), axis=1)
            s_t = np.sqrt(np.maximum(area_now, 1e-300) / np.maximum(self.area2, 1e-300))
            # T = (I - n n^T) D + s n n^T, so D - T = n (n^T D - s n^T) and |D - T| = |n^T D - s n^T|
            r = np.stack([np.einsum("ti,ti->t", n, D[j]) for j in range(3)], axis=1) - s_t[:, None] * n
            T = [D[j] - n * r[:, j, None] for j in range(3)]
            e_shape = float(a @ np.einsum("tj,tj->t", r, r))
            dv = X - step1
            e_rest = float(np.einsum("ki,kij,kj->", dv, B, dv, optimize=True))
            e = e_shape + e_rest
            energies.append(e)
            if prev is not None and abs(prev - e) <= tol * max(prev, 1e-300):
                break
            prev = e
            # right-hand side of the three vertices with the fourth eliminated: sum_j G_j^T T[:, :, j]
            rhs = rhs_fixed + np.einsum("kij,kj->ki", lag, X, optimize=True)
            for j in range(3):
                rhs += self.GT[j] @ T[j]
            if contacts is not None and active.size:
                W = (w_rows[active, None] * (z - u))[:, None, :] * contacts.coef[active][:, :, None]
                for d in range(3):
                    rhs[:, d] += np.bincount(contacts.slots[active].ravel(), weights=W[:, :, d].ravel(), minlength=k)
            x[:k] = chol.solve(rhs)
            # the fourth vertices: (a_t T g_4 - sum_j k34_j x_j) / k44
            x4[:] = (sum(T[j] * self.ag4[:, j, None] for j in range(3)) - self.K34 @ x[:k]) / self.k44[:, None]
            if contacts is None:
                # no penetration of the reference surface: project onto <x - p_m, d_q> >= eps
                gap = np.einsum("ki,ki->k", x[:k] - p_m, d_q) - margin
                low = gap < 0
                x[:k][low] -= gap[low, None] * d_q[low]
                if inside is not None and it in (iterations // 2, iterations - 1):
                    # and of the real skin, half-way and at the end (the verification after the loop catches the
                    # rest): vertices inside go to the closest skin point plus the margin
                    ins = np.flatnonzero(inside(x[:k]))
                    if ins.size:
                        x[ins] += push(x[:k], ins)
                continue
            if active.size:  # ADMM: z = feasible value of c(x) + u, u += c(x) - z
                q = contacts.values(x[:k], active)
                z = contacts.project(x[:k], active, q + u)
                u += q - z
            if it in skin_checks and it > 0:
                contacts.check_skin(x[:k])
            if info["refactors"] < refactors:
                new = contacts.violated(x[:k], 1e-3 * margin)
                new[active] = False
                new = np.flatnonzero(new)
                if new.size:
                    qn = contacts.values(x[:k], new)
                    active = np.concatenate([active, new])
                    z = np.concatenate([z, contacts.project(x[:k], new, qn)])
                    u = np.concatenate([u, np.zeros_like(qn)])
                    order = np.argsort(active, kind="stable")
                    active, z, u = active[order], z[order], u[order]
                    chol = self._constrained_factor(contacts, active, w_rows)
                    info["refactors"] += 1
        if contacts is not None:
            info["active_rows"] = int(active.size)
        return x[:k], energies, info
