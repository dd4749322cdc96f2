"""Independent oracles for the engine tests.

Nothing here calls ``certinit._core``: every quantity is recomputed from its definition with numpy / scipy /
clarabel so the engine can be checked against something it does not share code or derivations with.

Conventions (docs/api-contract.md): camera 2 has rotation ``R`` and centre ``c`` (camera-1 frame); a point
``X`` is seen along ``X/|X|`` in camera 1 and along ``R (X - c)`` in camera 2. With ``u = Rᵀ v'`` the
per-correspondence error is

    e(R, c) = inf over X in front of both cameras (points at infinity allowed) of max(∠(v, X), ∠(u, X - c)).

Two independent ways to compute it are provided:

* :func:`error_primal` — brute force: SLSQP over X (epigraph form, analytic gradients) from many starts,
  together with the point-at-infinity value ∠(v, u)/2. Every value it returns is *achieved* by an explicit X,
  so it is a rigorous upper bound on e (up to rounding).
* :func:`error_dual` — closed form from conic duality. At level ε < ∠(v,u)/2 (caps around v and u disjoint)
  the level is reachable iff c ∈ K1 − K2 with K1 = cone(cap(v, ε)), K2 = cone(cap(u, ε)) (X ∈ K1,
  X − c ∈ K2), a closed convex cone. Otherwise a separating normal n exists: n·v ≥ sin ε, −n·u ≥ sin ε,
  n·c < 0, |n| = 1. Hence the finite-point error is asin(s*) with
  s* = max_{|n|≤1, n·c≤0} min(n·v, −n·u), and by the minimax theorem
  s* = dist(0, S), S = {λ v − (1−λ) u − μ c : λ ∈ [0,1], μ ≥ 0} (a half-strip: the segment [v, −u] swept
  along −c). Then e = min(∠(v,u)/2, asin(min(1, s*))). The distance to a half-strip is computed exactly from
  its interior critical point and its three boundary pieces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, List, Optional, Sequence, Tuple

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog, minimize
from scipy.spatial.transform import Rotation

# ------------------------------------------------------------------------------------------------ basics


def unit(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between vectors (rows), accurate near 0 and π (atan2 of |a×b| and a·b)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def rotmat(rotvec: Sequence[float]) -> np.ndarray:
    return Rotation.from_rotvec(np.asarray(rotvec, dtype=np.float64)).as_matrix()


def perp_basis(v: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing the unit vector v to an orthonormal basis."""
    v = unit(v)
    a = np.array([1.0, 0.0, 0.0]) if abs(v[0]) < 0.6 else np.array([0.0, 1.0, 0.0])
    p = unit(np.cross(v, a))
    return p, np.cross(v, p)


# ---------------------------------------------------------------------------- (a) per-correspondence error


def _dist_half_strip(v: np.ndarray, u: np.ndarray, c: np.ndarray) -> np.ndarray:
    """dist(0, {λ v − (1−λ) u − μ c : λ∈[0,1], μ≥0}) for rows v, u (N,3) and one vector c (3,)."""
    n = v.shape[0]
    a = -u  # λ = 0 end
    d = v + u  # segment direction (from -u to v)
    best = np.full(n, np.inf)

    def seg(p0, dd):  # distance from 0 to the segment p0 + λ dd, λ ∈ [0,1]
        den = np.sum(dd * dd, axis=1)
        lam = np.where(den > 0, -np.sum(p0 * dd, axis=1) / np.where(den > 0, den, 1.0), 0.0)
        lam = np.clip(lam, 0.0, 1.0)
        return np.linalg.norm(p0 + lam[:, None] * dd, axis=1)

    best = np.minimum(best, seg(a, d))
    cc = float(c @ c)
    if cc == 0.0:
        return best

    def ray(p0):  # distance from 0 to p0 − μ c, μ ≥ 0
        mu = np.maximum(0.0, (p0 @ c) / cc)
        return np.linalg.norm(p0 - mu[:, None] * c, axis=1)

    best = np.minimum(best, ray(v))
    best = np.minimum(best, ray(a))
    # interior critical point: min |a + λ d − μ c| over (λ, μ) ∈ R²
    dd = np.sum(d * d, axis=1)
    dc = d @ c
    ad = np.sum(a * d, axis=1)
    ac = a @ c
    det = dd * cc - dc * dc
    ok = det > 1e-14 * np.maximum(dd * cc, 1e-300)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (-ad * cc + ac * dc) / det
        mu = (ac * dd - ad * dc) / det
    ok &= (lam >= 0) & (lam <= 1) & (mu >= 0)
    if np.any(ok):
        p = a[ok] + lam[ok, None] * d[ok] - mu[ok, None] * c
        best[ok] = np.minimum(best[ok], np.linalg.norm(p, axis=1))
    return best


def _dist_half_strip_batch(v: np.ndarray, u: np.ndarray, C: np.ndarray) -> np.ndarray:
    """:func:`_dist_half_strip` for many centres at once: v, u (N,3), C (K,3) nonzero -> (K, N)."""
    a = -u[None, :, :]
    d = (v + u)[None, :, :]
    c = C[:, None, :]
    cc = np.sum(c * c, axis=2)  # (K,1)
    dd = np.sum(d * d, axis=2)  # (1,N)
    ad = np.sum(a * d, axis=2)
    lam = np.clip(np.where(dd > 0, -ad / np.where(dd > 0, dd, 1.0), 0.0), 0.0, 1.0)
    best = np.broadcast_to(np.linalg.norm(a + lam[..., None] * d, axis=2), (C.shape[0], v.shape[0])).copy()
    for p0 in (v[None, :, :], a):
        mu = np.maximum(0.0, np.sum(p0 * c, axis=2) / cc)
        best = np.minimum(best, np.linalg.norm(p0 - mu[..., None] * c, axis=2))
    dc = np.sum(d * c, axis=2)
    ac = np.sum(a * c, axis=2)
    det = dd * cc - dc * dc
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (-ad * cc + ac * dc) / det
        mu = (ac * dd - ad * dc) / det
        ok = (det > 1e-14 * np.maximum(dd * cc, 1e-300)) & (lam >= 0) & (lam <= 1) & (mu >= 0)
        p = a + np.where(ok, lam, 0.0)[..., None] * d - np.where(ok, mu, 0.0)[..., None] * c
    best = np.where(ok, np.minimum(best, np.linalg.norm(p, axis=2)), best)
    return best


def errors_dual_batch(R: np.ndarray, C: np.ndarray, rays1: np.ndarray, rays2: np.ndarray) -> np.ndarray:
    """e_i(R, c) for each row c of C (K,3) and each correspondence i -> (K, N) (closed-form dual errors)."""
    v = unit(np.atleast_2d(rays1))
    u = unit(np.atleast_2d(rays2) @ np.asarray(R))
    inf_val = 0.5 * angle(v, u)
    fin = np.arcsin(np.minimum(1.0, _dist_half_strip_batch(v, u, np.atleast_2d(C))))
    return np.minimum(inf_val[None, :], fin)


def costs_dual_batch(R: np.ndarray, C: np.ndarray, rays1: np.ndarray, rays2: np.ndarray) -> np.ndarray:
    """max_i e_i(R, c) for each row c of C (K,3) -> (K,)."""
    v = unit(np.atleast_2d(rays1))
    u = unit(np.atleast_2d(rays2) @ np.asarray(R))
    inf_val = 0.5 * angle(v, u)
    fin = np.arcsin(np.minimum(1.0, _dist_half_strip_batch(v, u, np.atleast_2d(C))))
    return np.max(np.minimum(inf_val[None, :], fin), axis=1)


def error_dual(R: np.ndarray, c: np.ndarray, rays1: np.ndarray, rays2: np.ndarray) -> np.ndarray:
    """Exact per-correspondence errors by the closed-form dual (see module docstring). Vectorised, (N,)."""
    v = unit(np.atleast_2d(rays1))
    u = unit(np.atleast_2d(rays2) @ np.asarray(R))  # rows u_i = Rᵀ v'_i
    c = np.asarray(c, dtype=np.float64)
    inf_val = 0.5 * angle(v, u)
    s = _dist_half_strip(v, u, c)
    fin = np.arcsin(np.minimum(1.0, s))
    return np.minimum(inf_val, fin)


def cost_dual(R: np.ndarray, c: np.ndarray, rays1: np.ndarray, rays2: np.ndarray) -> float:
    return float(np.max(error_dual(R, c, rays1, rays2)))


def _ang_and_grad(w: np.ndarray, x: np.ndarray) -> Tuple[float, np.ndarray]:
    """∠(w, x) for unit w and its gradient with respect to x."""
    nx = np.linalg.norm(x)
    cr = np.cross(w, x)
    s = np.linalg.norm(cr)
    cth = float(w @ x)
    th = math.atan2(s, cth)
    if nx == 0 or s == 0:
        return th, np.zeros(3)
    xh = x / nx
    g = -(w - (w @ xh) * xh) / (nx * math.sin(th))
    return th, g


def triangulate_primal(v: np.ndarray, u: np.ndarray, c: np.ndarray, starts: int = 0,
                       rng: Optional[np.random.Generator] = None, n_best: int = 6,
                       polish: bool = False) -> Tuple[float, Optional[np.ndarray]]:
    """Brute-force inf over finite X of max(∠(v,X), ∠(u,X−c)) by SLSQP from many starts.

    Returns (value, X); value is the exact max angle at the returned X (an achieved value), X None if no
    start produced a finite point. ``starts`` extra random starts are added to the deterministic ones.
    """
    v = unit(v)
    u = unit(u)
    c = np.asarray(c, dtype=np.float64)
    cand: List[np.ndarray] = []
    scale = max(np.linalg.norm(c), 1e-12)
    # least-squares triangulation λ v − μ u = c
    A = np.c_[v, -u]
    lm, *_ = np.linalg.lstsq(A, c, rcond=None)
    if np.all(np.isfinite(lm)):
        cand += [lm[0] * v, c + lm[1] * u, 0.5 * (lm[0] * v + c + lm[1] * u)]
    for lam in np.logspace(-3, 5, 17):
        cand.append(lam * scale * v)
        cand.append(c + lam * scale * u)
        cand.append(lam * scale * unit(v + u) if np.linalg.norm(v + u) > 1e-12 else lam * scale * v)
    # Points almost at a camera centre: the infimum over X can be approached only there (an outlier whose v points
    # at camera 2's centre has error → ∠(v, c) as X → c along u; measured: 4e-12 baselines away).
    for lam in np.logspace(-12, -4, 5):
        cand.append(lam * scale * v)
        cand.append(c + lam * scale * u)
    if starts:
        rng = rng or np.random.default_rng(0)
        for _ in range(starts):
            cand.append(rng.normal(size=3) * scale * 10 ** rng.uniform(-2, 4))

    def f(z):
        return z[3]

    def fg(z):
        g = np.zeros(4)
        g[3] = 1.0
        return g

    def cons(z):
        x = z[:3]
        return np.array([z[3] - _ang_and_grad(v, x)[0], z[3] - _ang_and_grad(u, x - c)[0]])

    def cons_j(z):
        x = z[:3]
        _, g1 = _ang_and_grad(v, x)
        _, g2 = _ang_and_grad(u, x - c)
        return np.array([[*(-g1), 1.0], [*(-g2), 1.0]])

    def value(x):
        return max(float(angle(v, x)), float(angle(u, x - c)))

    best, bx = np.inf, None
    vals = [(value(x), i) for i, x in enumerate(cand)]
    vals.sort()
    for _, i in vals[:n_best]:
        x0 = cand[i]
        z0 = np.r_[x0, value(x0)]
        try:
            r = minimize(f, z0, jac=fg, method="SLSQP",
                         constraints=[{"type": "ineq", "fun": cons, "jac": cons_j}],
                         options={"ftol": 1e-16, "maxiter": 400})
            x = r.x[:3]
        except Exception:  # pragma: no cover - robustness only
            continue
        for xx in (x, x0):
            val = value(xx)
            if np.isfinite(val) and val < best:
                best, bx = val, xx.copy()
    # polish the best point with Nelder–Mead on the exact (non-smooth) objective
    if polish and bx is not None:
        r = minimize(lambda x: value(x), bx, method="Nelder-Mead",
                     options={"xatol": 1e-14 * max(1.0, np.linalg.norm(bx)), "fatol": 1e-17, "maxiter": 4000})
        if value(r.x) < best:
            best, bx = value(r.x), r.x.copy()
    return best, bx


def error_primal(R: np.ndarray, c: np.ndarray, rays1: np.ndarray, rays2: np.ndarray, thorough: bool = False,
                 ) -> Tuple[np.ndarray, List[Optional[np.ndarray]]]:
    """Brute-force per-correspondence errors: min(best finite X found, point-at-infinity ∠(v,u)/2).

    Uses :func:`triangulate_primal` (SLSQP in R³ from many starts, ~0.1 s per correspondence). Returns
    (errors (N,), points) where points[i] is the finite X attaining errors[i], or None when the point at
    infinity is at least as good (X at infinity along the bisector of v, u).
    """
    v = unit(np.atleast_2d(rays1))
    u = unit(np.atleast_2d(rays2) @ np.asarray(R))
    out = np.empty(len(v))
    pts: List[Optional[np.ndarray]] = []
    for i in range(len(v)):
        inf_val = 0.5 * float(angle(v[i], u[i]))
        # thorough: SLSQP from the 20 best starts, not 6 (scipy ≥ 1.16 stalls on some far-off poses from fewer),
        # then Nelder–Mead on the exact objective (SLSQP stalls at points a hair from a camera centre)
        kw = dict(n_best=20, polish=True) if thorough else {}
        val, x = triangulate_primal(v[i], u[i], c, rng=np.random.default_rng(i), **kw)
        if x is not None and val < inf_val:
            out[i] = val
            pts.append(x)
        else:
            out[i] = min(val, inf_val)
            pts.append(None)
    return out, pts


# ------------------------------------------------------------------------------- (b) fixed-rotation optimum


def _socp_feasible(v: np.ndarray, u: np.ndarray, eps: float, k: int, sign: float):
    """Clarabel SOCP: exist c (s·c_k = 1, |c_j| ≤ 1) and X_i with ∠(v_i,X_i) ≤ ε, ∠(u_i,X_i−c) ≤ ε?

    Correspondences whose ε-caps around v_i and u_i overlap are satisfied by a point at infinity and must be
    removed by the caller. Returns (status string, c or None).
    """
    import clarabel

    m = len(v)
    nv = 3 + 3 * m
    te = math.tan(eps)
    rows: List[int] = []
    cols: List[int] = []
    vals: List[float] = []
    b: List[float] = []  # right-hand sides: constraint row i of A has b[i]

    def add_row(entries: Iterable[Tuple[int, float]], rhs: float) -> None:
        """Append the constraint row len(b): A[row, col] = val for each (col, val), right-hand side rhs."""
        for col, val in entries:
            rows.append(len(b))
            cols.append(col)
            vals.append(val)
        b.append(rhs)

    # zero cone: sign * c_k = 1
    add_row([(k, sign)], 1.0)
    # nonnegative cone: 1 - c_j >= 0, 1 + c_j >= 0 (j != k)
    for j in range(3):
        if j == k:
            continue
        add_row([(j, 1.0)], 1.0)
        add_row([(j, -1.0)], 1.0)
    n_nonneg = len(b) - 1
    # second-order cones
    for i in range(m):
        xi = 3 + 3 * i
        p1, p2 = perp_basis(v[i])
        for vec in (te * v[i], p1, p2):
            # s = -A z ; s = (tanε v·X, p1·X, p2·X)
            add_row([(xi + d, -vec[d]) for d in range(3)], 0.0)
        q1, q2 = perp_basis(u[i])
        for vec in (te * u[i], q1, q2):
            add_row([e for d in range(3) for e in ((xi + d, -vec[d]), (d, vec[d]))], 0.0)
    r = len(b)
    A = sp.csc_matrix((vals, (rows, cols)), shape=(r, nv))
    P = sp.csc_matrix((nv, nv))
    q = np.zeros(nv)
    cones = [clarabel.ZeroConeT(1), clarabel.NonnegativeConeT(n_nonneg)] + [clarabel.SecondOrderConeT(3)] * (2 * m)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = 200
    solver = clarabel.DefaultSolver(P, q, A, np.array(b), cones, settings)
    sol = solver.solve()
    st = str(sol.status)
    c = np.array(sol.x[:3]) if "Solved" in st else None
    return st, c


@dataclass
class FixedRotationOracle:
    lo: float  # every ε < lo was proven infeasible by clean PrimalInfeasible answers for all normalisations
    hi: float  # exact cost (dual closed form) of the witness centre c_hi
    c_hi: np.ndarray
    unknown_steps: int  # bisection steps where the solver gave neither a clean feasible nor infeasible answer


def fixed_rotation_socp(R: np.ndarray, rays1: np.ndarray, rays2: np.ndarray, c_start: Optional[np.ndarray] = None,
                        iters: int = 40, rel_tol: float = 1e-7) -> FixedRotationOracle:
    """Smallest ε reachable with rotation R, by bisection on clarabel SOCP feasibility.

    Variables: c and the X_i. ∠(v_i, X_i) ≤ ε ⇔ |(I − v vᵀ) X_i| ≤ tan ε · v·X_i (one 3-D SOC), and
    ∠(u_i, X_i − c) ≤ ε likewise. The problem is invariant under scaling (c, X) → λ(c, X), λ > 0, so
    "unit centre" is expressed scale-free by the six normalisations s·c_k = 1 (k = 1..3, s = ±1) with
    |c_j| ≤ 1: every c ≠ 0 scales to one of them (its largest coordinate), and c = 0 is excluded.
    Correspondences with ∠(v_i,u_i) ≤ 2ε are dropped (satisfied by a point at infinity, for any c).

    Only a clean ``PrimalInfeasible`` for all six normalisations counts as infeasible (pitfalls.md §7);
    feasible answers are converted to a rigorous upper bound through the witness centre's exact cost.
    """
    v = unit(rays1)
    u = unit(rays2 @ R)
    cstart = unit(c_start) if c_start is not None else None
    if cstart is None:
        cstart = fixed_rotation_dense(R, rays1, rays2).c
    hi = cost_dual(R, cstart, rays1, rays2)
    c_hi = cstart.copy()
    lo = 0.0
    bracket_hi = hi
    unknown = 0
    half_ang = 0.5 * angle(v, u)
    for _ in range(iters):
        if bracket_hi - lo <= rel_tol * max(bracket_hi, 1e-15):
            break
        mid = 0.5 * (lo + bracket_hi)
        keep = half_ang > mid
        if not np.any(keep):
            bracket_hi = mid
            continue
        order = sorted(range(6), key=lambda kk: -((1 if kk < 3 else -1) * (c_hi[kk % 3])))
        feas = False
        all_infeasible = True
        for kk in order:
            k, s = kk % 3, (1.0 if kk < 3 else -1.0)
            st, c = _socp_feasible(v[keep], u[keep], mid, k, s)
            if c is not None and np.all(np.isfinite(c)) and np.linalg.norm(c) > 0:
                cost = cost_dual(R, c, rays1, rays2)
                if cost < hi:
                    hi, c_hi = cost, unit(c)
                if st == "Solved":
                    feas = True
                    all_infeasible = False
                    break
            if st != "PrimalInfeasible":
                all_infeasible = False
        if feas:
            bracket_hi = min(mid, hi) if hi >= mid else hi
            bracket_hi = max(bracket_hi, lo)
        elif all_infeasible:
            lo = mid
        else:
            unknown += 1
            bracket_hi = mid  # not proven either way: do not raise lo
    return FixedRotationOracle(lo=lo, hi=hi, c_hi=c_hi, unknown_steps=unknown)


@dataclass
class DenseFixed:
    value: float
    c: np.ndarray


def _sph(theta: float, phi: float) -> np.ndarray:
    return np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)])


def fixed_rotation_dense(R: np.ndarray, rays1: np.ndarray, rays2: np.ndarray, n_dirs: int = 2000,
                         extra: Iterable[np.ndarray] = (), seed: int = 0, fine: bool = True) -> DenseFixed:
    """min over unit c of max_i e_i(R, c) (closed-form dual errors): Fibonacci sphere + Nelder–Mead polish.

    Each sublevel set of c ↦ max_i e_i is an intersection of convex cones, so it is connected on the sphere
    and a polished best sample finds the minimum (not a proof; a rigorous upper bound since the value is
    achieved by the returned c). ``fine=False``: one start, short polish (for dense rotation searches).
    """
    k = np.arange(n_dirs) + 0.5
    th = np.arccos(1 - 2 * k / n_dirs)
    ph = np.pi * (1 + 5 ** 0.5) * k
    dirs = np.c_[np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)]
    extra = [unit(np.asarray(e))[None] for e in extra]
    if extra:
        dirs = np.vstack([dirs] + extra)
    vals = costs_dual_batch(R, dirs, rays1, rays2)
    best_i = np.argsort(vals)[: (3 if fine else 1)]
    best_val, best_c = float(vals[best_i[0]]), dirs[best_i[0]]
    g = np.linspace(-1.0, 1.0, 9)
    offs = np.array(np.meshgrid(g, g)).reshape(2, -1).T  # 81 offsets incl. (0,0) and diagonals
    h_stop = 1e-13 if fine else 1e-9
    for i in best_i:
        # pattern search on the tangent plane: move to the best of a 9x9 local grid, halve the grid when the
        # centre stays best (one batched evaluation per step)
        cur, val = dirs[i], float(vals[i])
        h = 2.0 / math.sqrt(n_dirs)
        for _ in range(400):
            if h < h_stop:
                break
            p1, p2 = perp_basis(cur)
            cand = unit(cur[None, :] + h * (offs[:, :1] * p1[None, :] + offs[:, 1:] * p2[None, :]))
            cv = costs_dual_batch(R, cand, rays1, rays2)
            j = int(np.argmin(cv))
            if cv[j] < val:
                cur, val = cand[j], float(cv[j])
                if abs(offs[j]).max() == 1.0:
                    h *= 2.0
            else:
                h *= 0.25
        if fine:
            # Nelder–Mead polish from the pattern-search result (the grid can stall on a ridge of the max)
            q1, q2 = perp_basis(cur)

            def f(z, c0=cur, q1=q1, q2=q2):
                return float(costs_dual_batch(R, unit(c0 + z[0] * q1 + z[1] * q2)[None], rays1, rays2)[0])

            z = np.zeros(2)
            step = 1e-3
            for _ in range(3):
                r = minimize(f, z, method="Nelder-Mead",
                             options={"xatol": 1e-14, "fatol": 1e-17, "maxiter": 600,
                                      "initial_simplex": np.array([z, z + [step, 0], z + [0, step]])})
                z = r.x
                step *= 0.03
            c2 = unit(cur + z[0] * q1 + z[1] * q2)
            v2 = cost_dual(R, c2, rays1, rays2)
            if v2 < val:
                cur, val = c2, v2
        if val < best_val:
            best_val, best_c = val, cur
    return DenseFixed(value=best_val, c=best_c)


# ------------------------------------------------------------------------------------------- (c) 2-D LP


@dataclass
class LPOracle:
    feasible: Optional[bool]  # None = too close to call at the oracle's tolerance
    margin: float  # max s with A_i p + b_i >= s |A_i| (and the box) ; > 0 strictly feasible, < 0 infeasible
    point: Optional[np.ndarray]


def lp2_highs(A: np.ndarray, b: np.ndarray, box: float = 1e6, tol: float = 1e-7) -> LPOracle:
    """{p : A p + b ≥ 0} ∩ [−box, box]² by HiGHS, through the normalised Chebyshev margin.

    margin = max s s.t. (A_i p + b_i)/|A_i| ≥ s, box − |p_k| ≥ s, s ≤ 1. Rows with A_i = 0 are decided by the
    sign of b_i. margin > tol → feasible, margin < −tol → infeasible, otherwise undecided (None).
    """
    A = np.asarray(A, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    nr = np.linalg.norm(A, axis=1)
    zero = nr == 0
    if np.any(b[zero] < 0):
        return LPOracle(False, float(np.min(b[zero])), None)
    An = A[~zero] / nr[~zero, None]
    bn = b[~zero] / nr[~zero]
    # variables (x, y, s): maximise s  ⇔ minimise −s ;  −An p + s ≤ bn
    Aub = np.vstack([np.c_[-An, np.ones(len(An))],
                     [[1, 0, 1], [-1, 0, 1], [0, 1, 1], [0, -1, 1]]])
    bub = np.r_[bn, box, box, box, box]
    r = linprog(c=[0, 0, -1], A_ub=Aub, b_ub=bub, bounds=[(None, None), (None, None), (None, 1.0)],
                method="highs")
    if r.status != 0:
        raise RuntimeError(f"HiGHS failed: {r.message}")
    s = float(r.x[2])
    feas = True if s > tol else (False if s < -tol else None)
    return LPOracle(feas, s, r.x[:2].copy())


def lp2_highs_plain(A: np.ndarray, b: np.ndarray, box: float = 1e6) -> bool:
    """Plain HiGHS feasibility status for {A p + b ≥ 0} ∩ box (for non-degenerate systems)."""
    r = linprog(c=[0, 0], A_ub=-np.asarray(A), b_ub=np.asarray(b), bounds=[(-box, box), (-box, box)],
                method="highs")
    if r.status == 0:
        return True
    if r.status == 2:
        return False
    raise RuntimeError(r.message)


# ----------------------------------------------------------------------------------- (d) caps and hulls


def sample_cap(rng: np.random.Generator, centre: np.ndarray, radius: float, n: int,
               boundary_share: float = 0.3) -> np.ndarray:
    """n unit vectors in the spherical cap (centre, radius): uniform by area, plus a share on the boundary."""
    centre = unit(centre)
    p1, p2 = perp_basis(centre)
    nb = int(boundary_share * n)
    cosr = math.cos(radius)
    z = rng.uniform(cosr, 1.0, size=n)
    z[:nb] = cosr
    rho = np.arccos(np.clip(z, -1, 1))
    phi = rng.uniform(0, 2 * np.pi, size=n)
    return (np.cos(rho)[:, None] * centre + np.sin(rho)[:, None] * (np.cos(phi)[:, None] * p1 +
                                                                     np.sin(phi)[:, None] * p2))


def sample_hull(rng: np.random.Generator, v: np.ndarray, w: np.ndarray, a: float, b: float, n: int) -> np.ndarray:
    """n unit vectors in cone-hull(cap(v,a) ∪ cap(w,b)): cap points and normalised positive combinations."""
    p = sample_cap(rng, v, a, n)
    q = sample_cap(rng, w, b, n)
    lam = rng.uniform(0, 1, size=(n, 1))
    lam[: n // 10] = 1.0
    lam[n // 10: n // 5] = 0.0
    lam[n // 5: n // 3] = rng.choice([1e-6, 1 - 1e-6, 0.5], size=(n // 3 - n // 5, 1))
    t = lam * p + (1 - lam) * q
    ok = np.linalg.norm(t, axis=1) > 1e-9
    return unit(t[ok])


def hull_margin(v: np.ndarray, w: np.ndarray, t: np.ndarray, a: float, b: float) -> float:
    """g(t) = min over unit n in the dual lens {n·v ≥ sin a, n·w ≥ sin b} of n·t̂ (closed form).

    t ∈ cone-hull(cap(v,a) ∪ cap(w,b)) ⇔ g(t) ≥ 0 (conic duality). Returns +inf when the dual lens is empty
    (the hull is not pointed: no constraint), including a or b ≥ π/2.
    """
    v, w, t = unit(v), unit(w), unit(t)
    if a >= np.pi / 2 or b >= np.pi / 2:
        return np.inf
    r1, r2 = np.pi / 2 - a, np.pi / 2 - b  # dual cap radii
    d = float(angle(v, w))
    if d > r1 + r2:
        return np.inf

    def in_c1(n):
        return n @ v >= math.sin(a) - 1e-12

    def in_c2(n):
        return n @ w >= math.sin(b) - 1e-12

    cands: List[np.ndarray] = []
    cands.append(-t)

    def circle_closest(ctr, ang, target):
        # point of the circle n·ctr = sin(ang) (dual-cap boundary, radius π/2 − ang) closest to target
        q = target - (target @ ctr) * ctr
        q = q - (q @ ctr) * ctr
        nq = np.linalg.norm(q)
        if nq < 1e-15:
            p1, _ = perp_basis(ctr)
            q = p1
        else:
            q = q / nq
        return math.sin(ang) * ctr + math.cos(ang) * q

    cands.append(circle_closest(v, a, -t))
    cands.append(circle_closest(w, b, -t))
    # intersections of the two boundary circles: n·v = sin a, n·w = sin b, |n| = 1
    cvw = float(v @ w)
    den = 1 - cvw ** 2
    if den > 1e-15:
        alpha = (math.sin(a) - math.sin(b) * cvw) / den
        beta = (math.sin(b) - math.sin(a) * cvw) / den
        base = alpha * v + beta * w
        rem = 1 - base @ base
        if rem >= -1e-15:
            nn = unit(np.cross(v, w))
            h = math.sqrt(max(rem, 0.0))
            cands += [base + h * nn, base - h * nn]
    else:
        # v = ±w: the lens is a cap (or a circle); closest points covered above
        pass
    vals = [float(n @ t) for n in cands if in_c1(n) and in_c2(n)]
    if not vals:  # numerically empty lens
        return np.inf
    return min(vals)


# -------------------------------------------------------------------------------------------- (e) rotations


def cube_rotations(rng: np.random.Generator, centre: np.ndarray, half_side: float, n_random: int) -> np.ndarray:
    """Angle-axis vectors in the cube: its 8 corners, 12 edge midpoints, 6 face centres, random points."""
    centre = np.asarray(centre, dtype=np.float64)
    s = np.array([-1.0, 0.0, 1.0])
    grid = np.array(np.meshgrid(s, s, s)).reshape(3, -1).T
    rnd = rng.uniform(-1, 1, size=(n_random, 3))
    # push half the random samples to the surface (extremes are on the boundary)
    k = n_random // 2
    ax = rng.integers(0, 3, size=k)
    rnd[np.arange(k), ax] = np.sign(rnd[np.arange(k), ax]) + (rnd[np.arange(k), ax] == 0)
    return centre + half_side * np.vstack([grid, rnd])


def sampled_rotation_radius(centre: np.ndarray, half_side: float, points: np.ndarray, n_random: int = 4000,
                            seed: int = 0) -> np.ndarray:
    """max over sampled R in the cube of ∠(Rᵀ p, R̄ᵀ p) for each point p (a lower estimate of the true max)."""
    rng = np.random.default_rng(seed)
    rv = cube_rotations(rng, centre, half_side, n_random)
    Rbar = rotmat(centre)
    pb = unit(points) @ Rbar  # rows R̄ᵀ p
    Rs = Rotation.from_rotvec(rv).as_matrix()  # (S,3,3)
    rp = np.einsum("sji,nj->sni", Rs, unit(points))  # rows Rᵀ p
    ang = angle(rp, pb[None, :, :])
    return ang.max(axis=0)


# -------------------------------------------------------------------------------------- (f) global search


@dataclass
class GlobalSearch:
    value: float
    rotvec: np.ndarray
    c: np.ndarray
    evaluated: int


def global_dense_search(rays1: np.ndarray, rays2: np.ndarray, centres: Sequence[np.ndarray], radius: float,
                        n_samples: int = 300, seed: int = 0, n_dirs: int = 400, polish: int = 3,
                        polish_iters: int = 200) -> GlobalSearch:
    """Dense rotation search: random rotations in balls of ``radius`` (rad) around each angle-axis centre, each
    scored by :func:`fixed_rotation_dense`, then the best few are polished by Nelder–Mead over the rotation.
    The returned value is achieved by (rotvec, c), i.e. it is an upper bound on the global optimum."""
    rng = np.random.default_rng(seed)
    best = (np.inf, None, None)
    scored = []
    count = 0
    for ctr in centres:
        ctr = np.asarray(ctr, dtype=np.float64)
        Rc = rotmat(ctr)
        samples = [np.zeros(3)]
        for _ in range(n_samples):
            d = unit(rng.normal(size=3)) * radius * rng.uniform(0, 1) ** (1 / 3)
            samples.append(d)
        for d in samples:
            rv = Rotation.from_matrix(rotmat(d) @ Rc).as_rotvec()
            f = fixed_rotation_dense(rotmat(rv), rays1, rays2, n_dirs=n_dirs, fine=False)
            count += 1
            scored.append((f.value, rv, f.c))
    scored.sort(key=lambda x: x[0])
    for val, rv, c in scored[:polish]:
        cbox = [c]  # the best centre so far, updated by obj (minimize calls obj only in this iteration)

        def obj(z, cbox=cbox):
            R = rotmat(z)
            f = fixed_rotation_dense(R, rays1, rays2, n_dirs=60, extra=[cbox[0]], fine=False)
            cbox[0] = f.c
            return f.value

        r = minimize(obj, rv, method="Nelder-Mead",
                     options={"xatol": 1e-10, "fatol": 1e-14, "maxiter": polish_iters,
                              "initial_simplex": np.vstack([rv] + [rv + 0.2 * radius * e for e in np.eye(3)])})
        f = fixed_rotation_dense(rotmat(r.x), rays1, rays2, n_dirs=n_dirs, extra=[cbox[0]])
        cand = [(val, rv, c), (f.value, r.x, f.c)]
        for cv in cand:
            if cv[0] < best[0]:
                best = cv
    return GlobalSearch(value=float(best[0]), rotvec=np.asarray(best[1]), c=np.asarray(best[2]), evaluated=count)


# ------------------------------------------------------------------------------------------------ misc


def pose_to_rc(rotation: np.ndarray, translation: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """cam2_from_cam1 (R, t) → (R, c) with c = −Rᵀ t (unit if t is)."""
    R = np.asarray(rotation, dtype=np.float64)
    return R, -R.T @ np.asarray(translation, dtype=np.float64)


def depths_in_front(R: np.ndarray, c: np.ndarray, rays1: np.ndarray, rays2: np.ndarray,
                    points: Sequence[Optional[np.ndarray]]) -> Tuple[np.ndarray, np.ndarray]:
    """Depths of triangulated points along the observed rays: (v·X, v'·R(X − c)); +inf for points at infinity
    (checked instead by the bisector direction being in front of both rays)."""
    d1, d2 = [], []
    u = unit(rays2 @ R)
    for i, X in enumerate(points):
        if X is None:
            bis = unit(rays1[i] + u[i])
            d1.append(np.inf if rays1[i] @ bis > 0 else -np.inf)
            d2.append(np.inf if u[i] @ bis > 0 else -np.inf)
        else:
            d1.append(float(rays1[i] @ X))
            d2.append(float(rays2[i] @ (R @ (X - c))))
    return np.array(d1), np.array(d2)
