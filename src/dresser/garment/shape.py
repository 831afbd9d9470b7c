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
of the target's quadratic problem; the lag converges fast because B is a small part of the system (tested: the
results match the per-target factorization to a small fraction of the margin), and it rides along the local-global
iterations at no extra cost. A triangle folded against its source normal gets the in-plane target with the fold
undone at its mean stretch (:meth:`_State._unflip`). Constraint <p~ - p^_m, d_q> >= eps and the contacts
(:mod:`.contact`): rows of an active set, penalties in the global matrix met exactly at convergence through ADMM
(:class:`ConstrainedSolve`), the matrix refactored when the set changes (numbers only:
:class:`~dresser.deform.sparse_cholesky.PatternedLDL`), Anderson acceleration between its checkpoints
(:class:`_Anderson`). d_b is the reference bone's direction, d_q = unit(p^_m - p^_b) the offset direction,
d_t = d_b x d_q normalized.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..deform.sparse_cholesky import Cholesky, PatternedLDL
from ..kernels import anderson
from ..kernels import shape as kernels


def _frames(V, F, n):
    P = V[F]
    area2 = np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
    p4 = P[:, 0] + n * np.sqrt(area2)[:, None]
    M = np.stack([p4 - P[:, 0], p4 - P[:, 1], p4 - P[:, 2]], axis=2)  # columns
    return M, area2


def _row_entries(slots, coef, w):
    """Entries (rows, cols, values) of the sum of w_r a_r a_r^T over rows with up to four entries each
    (``slots``, ``coef`` (r, 4)); zero entries left out."""
    C = coef * np.sqrt(w)[:, None]
    I = np.repeat(slots, slots.shape[1], axis=1).ravel()
    J = np.tile(slots, (1, slots.shape[1])).ravel()
    vals = (C[:, :, None] * C[:, None, :]).ravel()
    keep = vals != 0
    return I[keep], J[keep], vals[keep]


def _row_penalties(slots, coef, w, k):
    """(k, k) sum of w_r a_r a_r^T over rows with up to four entries each (``slots``, ``coef`` (r, 4))."""
    I, J, vals = _row_entries(slots, coef, w)
    return sp.csr_matrix((vals, (I, J)), shape=(k, k))


def _unit(v):
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return v / np.maximum(n, 1e-300)


class ShapeSystem:
    """The target-independent part of step 2 for one garment: frames, the eliminated shape stiffness and its
    factorization (built once per binding and per weights; :meth:`solve` per target)."""

    #: left out of a saved binding (:mod:`dresser.binding_file`): the factorization, made again from the stored
    #: pattern, ordering and matrix on loading (the same numbers)
    _unsaved = ("chol",)

    def _rebuild_unsaved(self):
        self.chol = self.ldl.factor(self.base_data)

    def __init__(self, src_V, F, *, tight=None, w_rl=0.05, w_fit=10.0, rows=()):
        k = src_V.shape[0]
        m = F.shape[0]
        self.k, self.F, self.w_rl, self.w_fit = k, F, w_rl, w_fit
        P = src_V[F]
        self.n_src = _unit(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]))
        t1 = _unit(P[:, 1] - P[:, 0])
        self.plane_basis = (t1, np.cross(self.n_src, t1))  # orthonormal basis of every source triangle's plane
        M, self.area2 = _frames(src_V, F, self.n_src)
        Minv = np.linalg.inv(M)
        # D_t = sum_a x_a g_a^T over the 4 nodes (3 vertices, then the 4th vertex, index k + t)
        g = np.empty((m, 4, 3))
        g[:, :3, :] = -Minv  # row j of M^-1 multiplies -(p~_j)
        g[:, 3, :] = Minv.sum(axis=1)
        self.g = g
        a = 0.5 * self.area2
        self.a = a
        self.area_total = float(a.sum())
        Kt = a[:, None, None] * np.einsum("tik,tjk->tij", g, g)
        # the fourth vertex of a triangle appears in that triangle's term only: eliminate it (Schur complement)
        self.k44 = np.ascontiguousarray(Kt[:, 3, 3])
        self.k34 = np.ascontiguousarray(Kt[:, :3, 3])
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
        self.base = (L + sp.diags(self.b + self.reg)).tocsr()
        # the union of the base pattern and every contact row's (``rows``: (r, s) vertex slots of the rows that
        # can be activated, fixed at bind time): each target refactors numerically only (PatternedLDL)
        B = self.base.tocoo()
        I, J = [B.row], [B.col]
        for slots in rows:
            slots = np.asarray(slots, np.int64)
            if slots.size:
                I.append(np.repeat(slots, slots.shape[1], axis=1).ravel())
                J.append(np.tile(slots, (1, slots.shape[1])).ravel())
        I, J = np.concatenate(I), np.concatenate(J)
        self.pattern = sp.csc_matrix((np.ones(I.size), (I, J)), shape=(k, k))
        self.pattern.sum_duplicates()
        self.pattern.sort_indices()
        ldl = PatternedLDL(self.pattern)
        self.base_data = np.zeros(self.pattern.nnz)
        self.base_data[ldl.positions(B.row, B.col)] += B.data
        self.ldl = ldl.analyse(self.base_data)  # the ordering and the elimination tree, shared by every target
        self.chol = self.ldl.factor(self.base_data)  # no contact row active
        # the shape term's right-hand side per global step is G_t T_t^T (three vertices, fourth eliminated) and the
        # fourth vertex is recovered from a_t T_t g_4
        ratio = self.k34 / self.k44[:, None]
        G = a[:, None, None] * (g[:, :3, :] - ratio[:, :, None] * g[:, 3:4, :])
        self.ag4 = a[:, None] * g[:, 3, :]
        self.G = np.ascontiguousarray(G)  # (m, 3, 3): G[t, a, j] scatters column j of T_t to corner a
        self.F = np.ascontiguousarray(F, np.int64)
        self.g = np.ascontiguousarray(g)

    def blocks(self, d_b, d_q):
        """Per-vertex 3x3 blocks B_p of E_rl + E_fit for the target directions."""
        d_t = _unit(np.cross(d_b, d_q))
        B = self.w_rl * self.vert_area[:, None, None] * (np.einsum("ki,kj->kij", d_b, d_b)
                                                         + np.einsum("ki,kj->kij", d_t, d_t))
        t = self.is_tight
        if t.any():
            B[t] += self.w_fit * self.vert_area[t, None, None] * np.einsum("ki,kj->kij", d_q[t], d_q[t])
        return B


class _State:
    """One target's local-global iteration: positions with the fourth vertices, energies, the fixed right-hand
    side. :meth:`step` runs one local step and one global solve (``extra_rhs`` added, ``chol`` the factorization to
    use, the binding's by default)."""

    def __init__(self, system, step1, d_b, d_q):
        self.s = system
        k, F = system.k, system.F
        self.B = system.blocks(d_b, d_q)
        self.step1 = np.ascontiguousarray(step1, np.float64)
        self.rhs_fixed = np.einsum("kij,kj->ki", self.B, step1)  # B p^
        self.lag = system.b[:, None, None] * np.eye(3)[None] - self.B  # (b I - B): moved to the right-hand side
        self.x = np.zeros((k + F.shape[0], 3))
        self.x[:k] = step1
        # initial 4th vertices from the step-1 triangles
        Q = step1[F]
        c = np.cross(Q[:, 1] - Q[:, 0], Q[:, 2] - Q[:, 0])
        self.x[k:] = Q[:, 0] + _unit(c) * np.sqrt(np.linalg.norm(c, axis=1))[:, None]
        self.energies = []
        self.prev = None
        m = F.shape[0]
        self.work = {"D": np.empty((m, 3, 3)), "T": np.empty((m, 3, 3)), "e_t": np.empty(m),
                     "flipped": np.empty(m, np.bool_), "e_p": np.empty(k)}

    @property
    def X(self):
        return self.x[:self.s.k]

    def step(self, tol, chol=None, extra_rhs=None):
        """One iteration; False (and no solve) when the energy changed by less than ``tol`` (relative)."""
        s = self.s
        k = s.k
        X = self.X
        x4 = self.x[k:]
        w = self.work
        # D_t = sum_a x_a g_a^T; T = (I - n n^T) D + s n n^T, so D - T = n (n^T D - s n^T) (kernels.shape)
        kernels.local_step(X, x4, s.F, s.g, s.n_src, s.area2, s.a, w["D"], w["T"], w["e_t"], w["flipped"])
        D, T = w["D"], w["T"]
        e_shape = float(w["e_t"].sum())
        # a triangle whose area vector now points against its source normal is mirrored within the source plane
        flipped = np.flatnonzero(w["flipped"])
        self.flipped = int(flipped.size)
        if flipped.size:
            e_shape += self._unflip(D, T, flipped)
        rhs = np.empty((k, 3))
        kernels.vertex_terms(X, self.step1, self.B, self.lag, self.rhs_fixed, rhs, w["e_p"])
        e = e_shape + float(w["e_p"].sum())
        self.energies.append(e)
        # at rounding level (an identity body, a stiff piece placed as a whole): nothing left to fit but noise,
        # unless contact rows still push (their penalties are not in e)
        flat = e <= 1e-16 * s.area_total
        if self.prev is not None and abs(self.prev - e) <= tol * max(self.prev, 1e-300) and not (
                flat and extra_rhs is not None):
            return False
        if flat and extra_rhs is None:
            return False
        self.prev = e
        # right-hand side of the three vertices with the fourth eliminated: sum over corners of T_t G_ta
        kernels.scatter_shape(s.F, s.G, T, rhs)
        if extra_rhs is not None:
            rhs += extra_rhs
        self.x[:k] = (chol or s.chol).solve(rhs)
        # the fourth vertices: (a_t T g_4 - sum_j k34_j x_j) / k44
        kernels.fourth_vertices(self.X, s.F, T, s.ag4, s.k34, s.k44, x4)
        return True

    def _unflip(self, D, T, f):
        """The triangles ``f`` are mirrored within their plane: the in-plane part A = B^T D B of their gradient (B
        the source plane's basis) has det A < 0. Their target's in-plane part becomes m U diag(1, -1) V^T
        (A = U S V^T, m the mean of S): the nearest rotation with the flip undone, at the triangle's mean stretch
        (keeping S itself would only pull a fold flat, toward zero area, and stop there). Brouet et al.'s target keeps any in-plane transform, a
        mirror included, because the free fourth vertex carries the normal: nothing would stop a contact from
        folding a triangle over its neighbours, nor unfold one that step 1 folded. Returns the energy added."""
        t1, t2 = self.s.plane_basis[0][f], self.s.plane_basis[1][f]
        Df = [D[f, j] for j in range(3)]
        Dt1 = Df[0] * t1[:, 0, None] + Df[1] * t1[:, 1, None] + Df[2] * t1[:, 2, None]
        Dt2 = Df[0] * t2[:, 0, None] + Df[1] * t2[:, 1, None] + Df[2] * t2[:, 2, None]
        A = np.stack([np.stack([np.einsum("ti,ti->t", t1, Dt1), np.einsum("ti,ti->t", t1, Dt2)], axis=1),
                      np.stack([np.einsum("ti,ti->t", t2, Dt1), np.einsum("ti,ti->t", t2, Dt2)], axis=1)], axis=1)
        U, S, Vt = np.linalg.svd(A)
        U[:, :, 1] *= -1.0
        dA = S.mean(axis=1)[:, None, None] * np.einsum("tab,tbc->tac", U, Vt) - A
        B = np.stack([t1, t2], axis=1)  # (f, 2, 3): rows t1, t2
        dM = np.einsum("tai,tab,tbj->tij", B, dA, B)  # B^T dA B as a 3x3 acting on the plane
        before = sum(np.einsum("ti,ti->t", Df[j] - T[f, j], Df[j] - T[f, j]) for j in range(3))
        for j in range(3):
            T[f, j] += dM[:, :, j]
        after = sum(np.einsum("ti,ti->t", Df[j] - T[f, j], Df[j] - T[f, j]) for j in range(3))
        return float(self.s.a[f] @ (after - before))


class _Anderson:
    """Anderson acceleration of a fixed-point map s -> g(s), depth m, in the difference form (Walker & Ni 2011):
    with the residual f = g - s and the last m differences of residuals (dF) and of iterates (dG), the next iterate
    is g - dG gamma, gamma the least-squares fit of f by dF (through the m x m normal equations, kept up to date one
    column at a time). The history is a ring of m rows; a step is three compiled passes over the state
    (:mod:`dresser.kernels.anderson`)."""

    def __init__(self, depth):
        self.depth = depth
        self.buffers = None
        self.reset()

    def reset(self):
        self.have_prev = False
        self.rows = []  # ring slots, oldest first
        self.M = np.zeros((0, 0))

    def residual(self, s, g):
        """|g - s| (and f = g - s kept for :meth:`step`)."""
        if self.buffers is None or self.buffers["f"].size != s.size:
            n, d = s.size, max(self.depth, 1)
            self.buffers = {"f": np.empty(n), "prev_f": np.empty(n), "prev_g": np.empty(n),
                            "dF": np.empty((d, n)), "dG": np.empty((d, n))}
            self.reset()
        return float(np.sqrt(anderson.residual(s, g, self.buffers["f"])))

    def step(self, g):
        """The next iterate after :meth:`residual` (``g`` itself while the history is empty, else a new array)."""
        b = self.buffers
        f = b["f"]
        if not self.have_prev or not self.depth:
            b["prev_f"][:] = f
            b["prev_g"][:] = g
            self.have_prev = True
            return g
        if len(self.rows) == self.depth:
            slot = self.rows.pop(0)
            self.M = self.M[1:, 1:]
        else:
            slot = len(self.rows)
        self.rows.append(slot)
        rows = np.array(self.rows, np.int64)
        n = rows.size
        col, rhs = np.empty(n), np.empty(n)
        anderson.push(f, g, b["prev_f"], b["prev_g"], b["dF"], b["dG"], slot, rows, col, rhs)
        M = np.empty((n, n))
        M[:n - 1, :n - 1] = self.M
        M[:, n - 1] = M[n - 1, :] = col
        self.M = M
        A = M.copy()
        A[np.diag_indices_from(A)] += 1e-12 * np.trace(A) + 1e-300
        gamma = np.linalg.solve(A, rhs)
        out = np.empty_like(g)
        anderson.combine(g, b["dG"], rows, gamma, out)
        return out


def _row_rhs(slots, coef, w, z, k):
    """(k, 3) sum over rows of w_r a_r z_r^T (rows of up to four entries)."""
    W = (w[:, None] * z)[:, None, :] * coef[:, :, None]
    flat = slots.ravel()
    return np.stack([np.bincount(flat, weights=W[:, :, d].ravel(), minlength=k) for d in range(3)], axis=1)


class ConstrainedSolve:
    """Step 2 on one target with the garment's contacts (:class:`~dresser.garment.contact.Contacts`).

    Every contact row found violated joins an active set; active rows are penalties in the global matrix (weight
    ``rho`` x the shape stiffness of their vertices) pulling each row's value toward its feasible value, with
    ADMM's scaled dual u (z = feasible value of c(x) + u, u += c(x) - z), so an active row is met exactly at
    convergence and the shape term smooths every correction. The matrix is refactored when rows join. Rows that are
    not active cost nothing: no damping where nothing touches. ``rho``: a number, or one per garment vertex.
    """

    def __init__(self, system, step1, d_b, d_q, contacts, margin, *, rho=1.0):
        self.s, self.c, self.margin = system, contacts, margin
        self.state = _State(system, step1, d_b, d_q)
        self.stiffness = system.L.diagonal() * rho  # (a weight per vertex: the rows average it with the stiffness)
        self.active = np.zeros(0, np.int64)
        self.w = np.zeros(0)
        self.z = np.zeros((0, 3))
        self.u = np.zeros((0, 3))
        self.chol = system.chol
        self.refactors = 0
        self.ldl = system.ldl

    @property
    def X(self):
        return self.state.X

    @property
    def energies(self):
        return self.state.energies

    def violated(self, rows=None):
        return self.c.violated(self.X, 1e-3 * self.margin, rows)

    def activate(self, rows, drop=None):
        """Add ``rows`` (indices of contact rows) to the active set, remove the active set's entries ``drop`` (a
        mask over it), and refactor when anything changed; returns how many rows joined or left."""
        rows = np.setdiff1d(np.asarray(rows, np.int64), self.active)
        keep = np.ones(self.active.size, bool) if drop is None else ~drop
        if rows.size == 0 and keep.all():
            return 0
        q = self.c.values(self.X, rows)
        self.active = np.concatenate([self.active[keep], rows])
        self.w = np.concatenate([self.w[keep], self.c.weights(self.stiffness, rows)])
        self.z = np.concatenate([self.z[keep], self.c.project(self.X, rows, q)])
        self.u = np.concatenate([self.u[keep], np.zeros_like(q)])
        if self.active.size:
            I, J, vals = _row_entries(self.c.slots[self.active], self.c.coef[self.active], self.w)
            pos = self.ldl.positions(I, J)
            if (pos >= 0).all():  # the usual case: the rows the binding knew
                data = self.s.base_data + np.bincount(pos, weights=vals, minlength=self.s.base_data.size)
                self.chol = self.ldl.factor(data)
            else:
                self.chol = Cholesky(self.s.base + sp.csr_matrix((vals, (I, J)), shape=(self.s.k, self.s.k)))
        else:
            self.chol = self.s.chol
        self.refactors += 1
        return int(rows.size + (~keep).sum())

    def update_active(self):
        """Rows violated now join; active rows whose dual is zero (feasible without being pushed) leave, so they
        stop damping motion. Returns how many changed."""
        return self.activate(np.flatnonzero(self.violated()), drop=~self.pushing())

    def _pack(self):
        st = self.state
        return np.concatenate([st.x.ravel(), self.z.ravel(), self.u.ravel()])

    def _unpack(self, v):
        st = self.state
        n, a = st.x.size, self.z.size
        st.x[:] = v[:n].reshape(st.x.shape)
        self.z = v[n:n + a].reshape(self.z.shape).copy()
        self.u = v[n + a:].reshape(self.u.shape).copy()

    def run(self, iterations, *, tol=1e-5, checkpoints=(), anderson=5):
        """Up to ``iterations`` local-global steps. At the steps in ``checkpoints`` the skin is linearized again and
        the active set updated (:meth:`update_active`: one refactorization when it changed); between them the set is
        fixed.

        ``anderson``: depth of Anderson acceleration (Walker & Ni 2011; Peng et al. 2018 for local-global solvers)
        of the fixed-point map (positions, fourth vertices, ADMM's z and u) -> one step, 0 for none. The history
        restarts whenever the map changes (a checkpoint changed the set) and whenever a residual grows by more than
        half (then the plain step is taken)."""
        c = self.c
        accel = _Anderson(anderson)
        last_res = np.inf
        for it in range(iterations):
            s_k = self._pack()
            extra = None
            if self.active.size:
                extra = _row_rhs(c.slots[self.active], c.coef[self.active], self.w, self.z - self.u, self.s.k)
            if not self.state.step(tol, self.chol, extra):
                break
            if self.active.size:  # ADMM: z = feasible value of c(x) + u, u += c(x) - z
                q = c.values(self.X, self.active)
                self.z = c.project(self.X, self.active, q + self.u)
                self.u += q - self.z
            changed = False
            if it in checkpoints:
                c.check_skin(self.X)
                changed = self.update_active() > 0
            if changed:
                accel.reset()
                last_res = np.inf
                continue
            if not anderson:
                continue
            g_k = self._pack()
            res = accel.residual(s_k, g_k)
            if res > 1.5 * last_res:  # the extrapolation overshot: plain step, fresh history
                accel.reset()
            self._unpack(accel.step(g_k))
            last_res = res
        return self

    def pushing(self, tol=1e-9):
        """(active,) bool: active rows whose dual is nonzero (the constraint pushes) or whose value is infeasible."""
        return np.linalg.norm(self.u, axis=1) > tol * max(self.margin, 1e-300)

    def info(self):
        return {"refactors": int(self.refactors), "active_rows": int(self.active.size),
                "rows": int(self.c.n_rows), "iterations": len(self.state.energies)}
