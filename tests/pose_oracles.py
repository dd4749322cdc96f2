"""Independent oracles for the camera-pose tests (nothing here calls ``certinit._core``).

Convention (docs/api-contract.md): a camera with rotation R (cam_from_world) and centre C sees X along
R (X − C); the error of observation i is ∠(v_i, R (X_i − C)).

* :func:`camera_errors` — the definition, in numpy.
* :func:`fixed_rotation_socp` — the best centre for a fixed rotation (L∞ triangulation): bisection on the level,
  each level an SOCP feasibility problem in the *tangent* form ‖(I − w wᵀ)(X − C)‖ ≤ tan(α)·w·(X − C) solved by
  the clarabel Python package (the engine uses another parametrisation and its own active-set logic). Only a
  clarabel point whose exact cost (numpy) is within its level counts as feasible, so the returned value is
  achieved by an explicit centre: a rigorous upper bound on the fixed-rotation optimum.
* :func:`synthetic_pose` — random instances (perspective, 360°, outliers).
"""

from __future__ import annotations

from typing import Optional, Tuple

import clarabel
import numpy as np
import scipy.sparse as sp
from scipy.spatial.transform import Rotation

from oracles import angle, perp_basis, unit


def camera_errors(R: np.ndarray, C: np.ndarray, X: np.ndarray, v: np.ndarray) -> np.ndarray:
    return angle(unit(v), (np.asarray(X) - C) @ np.asarray(R).T)


def _feasible_centre(w: np.ndarray, X: np.ndarray, alpha: float) -> Optional[np.ndarray]:
    n = len(X)
    rows, b = [], []
    t = np.tan(alpha)
    for i in range(n):
        e1, e2 = perp_basis(w[i])
        for vec, s in ((w[i], t), (e1, 1.0), (e2, 1.0)):
            # s·vec·(X − C) ∈ cone component: A C + slack = b with A = s·vec, b = s·vec·X.
            rows.append(s * vec)
            b.append(s * vec @ X[i])
    A = sp.csc_matrix(np.array(rows))
    P = sp.csc_matrix((3, 3))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(P, np.zeros(3), A, np.array(b), [clarabel.SecondOrderConeT(3)] * n, settings)
    sol = solver.solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        return None
    return np.array(sol.x)


def fixed_rotation_socp(R: np.ndarray, X: np.ndarray, v: np.ndarray, rel_tol: float = 1e-8,
                        c_start: Optional[np.ndarray] = None) -> Tuple[float, np.ndarray]:
    """(exact cost, centre) of the best centre found for rotation R (cam_from_world)."""
    X = np.asarray(X, dtype=np.float64)
    w = unit(v) @ np.asarray(R)  # rows Rᵀ v_i
    best_c = X.mean(axis=0) - 3.0 * np.sqrt(((X - X.mean(0)) ** 2).sum(1).mean()) * w.mean(0) if c_start is None \
        else np.asarray(c_start, dtype=np.float64)
    best = camera_errors(R, best_c, X, v).max()
    lo, hi = 0.0, min(best, np.pi / 2 - 1e-6)
    for _ in range(80):
        if hi - lo <= rel_tol * hi:
            break
        mid = 0.5 * (lo + hi)
        c = _feasible_centre(w, X, mid)
        if c is not None:
            e = camera_errors(R, c, X, v).max()
            if e < best:
                best, best_c = e, c
            if e <= mid * (1 + 1e-6):
                hi = mid
                continue
        lo = mid
    return float(best), best_c


def synthetic_pose(rng: np.random.Generator, n: int, noise_rad: float = 6e-4, kind: str = "perspective",
                   outliers: int = 0) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(X, rays, R, C): world points and unit bearings of a random camera (cam_from_world R, centre C)."""
    R = Rotation.random(random_state=rng).as_matrix()
    C = rng.normal(size=3)
    if kind == "perspective":  # 60° field of view, depths 2–6
        h = np.tan(np.radians(30))
        d = np.c_[rng.uniform(-h, h, size=(n, 2)), np.ones(n)]
    elif kind == "360":
        d = rng.normal(size=(n, 3))
    elif kind == "planar":  # points on one world plane (the DLT on bearings is degenerate there)
        n_w = unit(rng.normal(size=3))
        e1 = unit(np.cross(n_w, [1.0, 0, 0] if abs(n_w[0]) < 0.9 else [0, 1.0, 0]))
        e2 = np.cross(n_w, e1)
        centre = C + 4.0 * R[2]  # a point 4 units along the optical axis (R[2] = camera z in world)
        X = centre + rng.uniform(-1.5, 1.5, size=(n, 1)) * e1 + rng.uniform(-1.5, 1.5, size=(n, 1)) * e2
        pc = (X - C) @ R.T
        keep = pc[:, 2] > 0.5
        X, pc = X[keep], pc[keep]
        rays = unit(unit(pc) + noise_rad * rng.normal(size=pc.shape))
        return X, rays, R, C
    else:
        raise ValueError(kind)
    d = unit(d)
    pc = d * rng.uniform(2, 6, size=(n, 1))
    X = pc @ R + C  # rows Rᵀ pc + C
    rays = unit(d + noise_rad * rng.normal(size=(n, 3)))
    for i in range(outliers):
        rays[i] = unit(rays[i] + 0.2 * rng.normal(size=3))
    return X, rays, R, C
