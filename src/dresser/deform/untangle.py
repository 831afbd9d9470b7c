"""Remove inverted tets that ARAP leaves, by a local foldover-free optimization.

Energy (Garanzha, Kaporin, Kudryavtseva, Protais, Ray, Sokolov 2021, "Foldover-free maps in 50 lines of code"),
per tet with Jacobian J relative to its rest shape, divided by the global scale s::

    f_eps(J) = |J|_F^2 / (3 chi(det J, eps)^(2/3)) + lam * (det(J)^2 + 1) / (2 chi(det J, eps)),
    chi(D, eps) = (D + sqrt(eps^2 + D^2)) / 2

``chi`` is positive for every D, so the energy is finite on inverted tets and, as eps falls, acts as a barrier
that pushes det J > 0 while keeping tets close to a scaled rotation. It is minimized with L-BFGS over the free
cage vertices near the inverted tets only (the rest of the cage stays put).

Some inversions are forced by the constraints themselves (a target head that folds four of its own vertices the
other way round, or pushes a free vertex between two of its sheets): no placement of free vertices removes them.
``release`` lets chosen constrained vertices move too, held to their constraint by a quadratic penalty
``w_pen |x - anchor|^2 / (s h)^2`` (a displacement of one cage edge costs about one tet's energy): the constraints
stay exact everywhere else, and the report shows the residual where they gave way.
"""

from __future__ import annotations

import numpy as np

from ..cage.quality import grow_rings


def _energy_grad(J, eps, lam):
    j00, j01, j02, j10, j11, j12, j20, j21, j22 = (J[:, i, k] for i in range(3) for k in range(3))
    c = np.stack([j11 * j22 - j12 * j21, j12 * j20 - j10 * j22, j10 * j21 - j11 * j20,
                  j02 * j21 - j01 * j22, j00 * j22 - j02 * j20, j01 * j20 - j00 * j21,
                  j01 * j12 - j02 * j11, j02 * j10 - j00 * j12, j00 * j11 - j01 * j10], axis=1).reshape(-1, 3, 3)
    det = j00 * c[:, 0, 0] + j01 * c[:, 0, 1] + j02 * c[:, 0, 2]
    root = np.sqrt(eps * eps + det * det)
    # (D + sqrt(eps^2 + D^2)) / 2 without cancellation for D << 0
    chi = np.where(det >= 0, 0.5 * (det + root), 0.5 * eps * eps / np.maximum(root - det, 1e-300))
    dchi = 0.5 * (1.0 + det / root)
    n2 = np.einsum("tij,tij->t", J, J)
    c23 = np.cbrt(chi)
    c23 *= c23  # chi^(2/3), by a cube root (several times faster than a power)
    f = n2 / (3.0 * c23) + lam * (det * det + 1.0) / (2.0 * chi)
    # df/dJ = 2J/(3 chi^2/3) + [ -2/9 n2 chi^-5/3 dchi + lam (det/chi - (det^2+1) dchi / (2 chi^2)) ] cof(J)
    ddet = -2.0 / 9.0 * n2 / (c23 * chi) * dchi + lam * (det / chi - (det * det + 1.0) * dchi / (2.0 * chi * chi))
    g = 2.0 * J / (3.0 * c23)[:, None, None] + ddet[:, None, None] * c
    return f, g, det


def untangle(solver, X, s, *, seeds=None, rings=2, lam=1.0, max_outer=12, max_iter=200, release=None, anchor=None,
             h=1.0, w_pen=1.0, hand_on=None):
    """Move free cage vertices near inverted tets until no tet is inverted (or the budget ends).

    Parameters
    ----------
    solver : ArapSolver
    X : (n, 3) float64
        Deformed cage from ARAP.
    s : float
        Global scale of the deformation (Jacobians are measured relative to s * rest).
    seeds : (t,) bool, optional
        Which inverted tets to repair (default all); the optimized region is their ``rings``-ring neighbourhood.
    release : (n,) bool, optional
        Constrained vertices that may move (within the region), penalized towards ``anchor (n, 3)`` (default: their
        positions in ``X``) with weight ``w_pen / (s h)^2``.
    hand_on : int, optional
        After this many outer iterations, stop if every tet still inverted has a constrained vertex (for a caller
        that releases more constraints next).

    Returns
    -------
    X : (n, 3) float64
    info : dict
        inverted_before, inverted_after, moved_vertices, outer_iterations.
    """
    T, vol = solver.T, solver.vol
    n = X.shape[0]
    X = X.copy()
    inverted = solver.inverted(X)
    info = {"inverted_before": int(inverted.sum()), "inverted_after": int(inverted.sum()), "moved_vertices": 0,
            "outer_iterations": 0}
    if seeds is not None:
        inverted = inverted & seeds
    if not inverted.any():
        return X, info
    is_fixed = np.zeros(n, bool)
    is_fixed[solver.fixed] = True
    region = np.zeros(n, bool)
    region[T[inverted].ravel()] = True
    region = grow_rings(T, region, rings)
    movable = ~is_fixed if release is None else ~is_fixed | (np.asarray(release, bool) & is_fixed)
    var = np.flatnonzero(region & movable)
    if var.size == 0:
        return X, info
    pen = is_fixed[var]
    target = (X if anchor is None else np.asarray(anchor, np.float64))[var]
    wp = w_pen / (s * h) ** 2
    in_var = np.zeros(n, bool)
    in_var[var] = True
    tets = np.flatnonzero(in_var[T].any(axis=1))
    Tl, vl = T[tets], vol[tets] / vol[tets].mean()
    tl = tets.size
    # the solver's gradient operator restricted to these tets (rows j t + k: column j of tet k's gradient) and split
    # into the free columns and a constant part: J = (A z + c0) / s and dE/dz = A^T (dE/dJ): two sparse products
    # per evaluation instead of batched 3x4 products
    t_all = T.shape[0]
    G_rows = solver.grad_op[(np.arange(3)[:, None] * t_all + tets[None, :]).ravel()]
    A = G_rows[:, var].tocsr()
    AT = A.T.tocsr()
    c0 = np.asarray(G_rows @ X) - A @ X[var]
    w = np.tile(vl / s, 3)[:, None]

    def jacobians(Z):
        Jc = (A @ Z + c0) / s  # (3 tl, 3): [j tl + k, i] = J_k[i, j]
        return Jc.reshape(3, tl, 3).transpose(1, 2, 0)

    def fun(z, eps):
        Z = z.reshape(-1, 3)
        f, g, _ = _energy_grad(jacobians(Z), eps, lam)
        grad = AT @ (g.transpose(2, 0, 1).reshape(3 * tl, 3) * w)
        e = float((vl * f).sum())
        if pen.any():
            D = Z[pen] - target[pen]
            e += wp * float((D * D).sum())
            grad[pen] += 2.0 * wp * D
        return e, grad.ravel()

    from scipy.optimize import minimize  # here, not at import: only 'flipfree' needs it, not every hair run

    z = X[var].ravel().copy()
    d_min = float(np.linalg.det(jacobians(X[var])).min())
    eps = 1.0
    for outer in range(max_outer):
        e_prev = fun(z, eps)[0]
        res = minimize(fun, z, args=(eps,), jac=True, method="L-BFGS-B",
                       options={"maxiter": max_iter, "gtol": 1e-10, "ftol": 1e-12})
        z = res.x
        X[var] = z.reshape(-1, 3)
        dets = np.linalg.det(jacobians(X[var]))
        d_min = float(dets.min())
        info["outer_iterations"] = outer + 1
        if d_min > 0 and outer > 0:
            break
        if hand_on is not None and outer + 1 >= hand_on:
            # what is still inverted touches constrained vertices only: most likely forced by them, which the
            # caller's next round releases, so more eps levels here would mostly be spent in vain
            still = dets <= 0
            if is_fixed[Tl[still]].any(axis=1).all():
                info["handed_on"] = True
                break
        # the paper's schedule: shrink eps as fast as the energy decrease allows, keeping chi(d_min) positive
        sigma = max(1.0 - res.fun / e_prev, 0.1) if e_prev > 0 else 0.1
        root = np.sqrt(eps * eps + d_min * d_min)
        chi_min = 0.5 * (d_min + root) if d_min >= 0 else 0.5 * eps * eps / (root - d_min)
        mu = (1.0 - sigma) * chi_min
        eps = 2.0 * np.sqrt(mu * (mu - d_min)) if d_min < mu else 1e-8
    X[var] = z.reshape(-1, 3)
    info["inverted_after"] = int(solver.inverted(X).sum())
    info["moved_vertices"] = int(var.size)
    info["released_constraints"] = int(pen.sum())
    return X, info


def untangle_released(solver, X, s, h, *, max_rounds=3, rings=1, max_iter=100, early_outer=4):
    """Untangle with constraints released where they force inversions: first only the constrained vertices of the
    inverted tets, then one and two vertex rings around them, until no tet is inverted (or ``max_rounds``).

    Returns (X, info) with info: inverted_before, inverted_after, released_constraints, rounds, per round counts.
    """
    n = X.shape[0]
    anchor = X.copy()
    is_fixed = np.zeros(n, bool)
    is_fixed[solver.fixed] = True
    inverted = solver.inverted(X)
    info = {"inverted_before": int(inverted.sum()), "inverted_after": int(inverted.sum()), "released_constraints": 0,
            "rounds": []}
    released = np.zeros(n, bool)
    for k in range(max_rounds):
        if not inverted.any():
            break
        seed = np.zeros(n, bool)
        seed[solver.T[inverted].ravel()] = True
        released |= grow_rings(solver.T, seed, k) & is_fixed
        # rounds before the last hand on after a few eps levels when only tets at constrained vertices are left:
        # the next round releases those, so more eps levels here would be spent in vain
        X, r = untangle(solver, X, s, rings=rings, max_iter=max_iter, release=released, anchor=anchor, h=h,
                        hand_on=early_outer if k < max_rounds - 1 else None)
        inverted = solver.inverted(X)
        info["rounds"].append({"released_rings": k, "inverted_after": int(inverted.sum()),
                               "moved_vertices": r["moved_vertices"]})
    info["inverted_after"] = int(inverted.sum())
    info["released_constraints"] = int((released & (np.abs(X - anchor).max(axis=1) > 0)).sum())
    return X, info
