#!/usr/bin/env python
"""Is a convex relaxation enough to prove a real pair INCONSISTENT? (measured and dropped; not a test)

Every verified pair (≥ 15 correspondences) of a shared real project is certified with the CLI's settings, and
its L∞ lower bound is also computed by Shor's semidefinite relaxation of the essential-matrix problem:

    minimise γ²  s.t.  (x2ᵢᵀ E x1ᵢ)² ≤ γ²  for every i,  E Eᵀ = I − t tᵀ,  tᵀt = 1,  tᵀE = 0,

lifted to X = [e; t; 1][e; t; 1]ᵀ ⪰ 0 (13 × 13, clarabel). A pose whose L∞ angular error is ε has
|x2ᵀ E x1| ≤ sin α + sin β ≤ 2 sin ε for every correspondence (α, β: the two bearings' angles to a common epipolar
plane), so ε ≥ asin(γ*/2) is a lower bound (up to the solver's accuracy: this script does not verify a dual
certificate, which a product use would have to). Printed per pair: the certificate's status and UB, the SDP bound,
in pixels, and its solve time.

Usage:  python benchmarks/sdp_relaxation.py [--project sacre_coeur]
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
N = 13  # e (9, row-major), t (3), 1
ONE = 12


def E(j: int, k: int) -> int:
    """Index of E[j, k] in the lifted vector."""
    return 3 * j + k


def T(j: int) -> int:
    """Index of t[j] in the lifted vector."""
    return 9 + j


def _svec_index(i: int, j: int) -> int:
    """clarabel's PSD-triangle layout: the upper triangle by columns."""
    i, j = min(i, j), max(i, j)
    return j * (j + 1) // 2 + i


def _trace_row(entries: dict) -> np.ndarray:
    """Coefficients on svec(X) of Σ C_ij X_ij, C symmetric with C_ij = C_ji = v for each (i, j): v."""
    row = np.zeros(N * (N + 1) // 2)
    for (i, j), v in entries.items():
        row[_svec_index(i, j)] += v if i == j else np.sqrt(2.0) * v
    return row


def sdp_bound(rays1: np.ndarray, rays2: np.ndarray) -> tuple[float, str]:
    """γ*² of the relaxation (the largest algebraic error |x2ᵀ E x1| a lifted solution needs, squared)."""
    import clarabel

    eq, rhs = [_trace_row({(ONE, ONE): 1.0})], [1.0]
    for j in range(3):
        for k in range(j, 3):
            c: dict = {}
            for m in range(3):
                key = (min(E(j, m), E(k, m)), max(E(j, m), E(k, m)))
                c[key] = c.get(key, 0.0) + (1.0 if j == k else 0.5)
            c[(T(j), T(k))] = c.get((T(j), T(k)), 0.0) + (1.0 if j == k else 0.5)
            eq.append(_trace_row(c))
            rhs.append(1.0 if j == k else 0.0)
    eq.append(_trace_row({(T(j), T(j)): 1.0 for j in range(3)}))
    rhs.append(1.0)
    for k in range(3):
        eq.append(_trace_row({(T(j), E(j, k)): 0.5 for j in range(3)}))
        rhs.append(0.0)
    rows = []
    for x1, x2 in zip(rays1, rays2):
        a = np.outer(x2, x1).ravel()
        rows.append(_trace_row({(p, q): a[p] * a[q] for p in range(9) for q in range(p, 9)}))
    ns, m, neq = N * (N + 1) // 2, len(rows), len(eq)
    a_mat = sp.vstack([
        sp.csc_matrix(np.hstack([np.array(eq), np.zeros((neq, 1))])),
        sp.csc_matrix(np.hstack([np.array(rows), -np.ones((m, 1))])),
        sp.csc_matrix(np.hstack([-np.eye(ns), np.zeros((ns, 1))])),
    ]).tocsc()
    b = np.concatenate([rhs, np.zeros(m), np.zeros(ns)])
    q = np.zeros(ns + 1)
    q[-1] = 1.0
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    cones = [clarabel.ZeroConeT(neq), clarabel.NonnegativeConeT(m), clarabel.PSDTriangleConeT(N)]
    sol = clarabel.DefaultSolver(sp.csc_matrix((ns + 1, ns + 1)), q, a_mat, b, cones, settings).solve()
    return float(sol.obj_val), str(sol.status)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--project", default="sacre_coeur", choices=("kermit", "bundler_et", "sacre_coeur"))
    args = ap.parse_args()
    from certinit.colmap.reader import BearingCache, pair_correspondences, read_project
    from certinit.runner.pair import CertifySettings, certify_correspondences, pair_focal_px

    work = tempfile.mkdtemp(prefix="certinit-sdp-")
    subprocess.run(["tar", "xJf", str(SHARED / "data" / "real-projects.tar.xz"), "-C", work], check=True)
    project = read_project(str(Path(work) / args.project / "database.db"))
    cache = BearingCache(project)
    print(f"{'pair':>12}{'N':>6}  {'status':<13}{'UB px':>8}{'SDP LB px':>11}{'SDP s':>8}")
    for pid in sorted(project.geometries):
        pc = pair_correspondences(project, pid, cache)
        if pc.error is not None or pc.num_used < 15:
            continue
        focal = pair_focal_px(project, pc.image_id1, pc.image_id2)
        cert = certify_correspondences(pc, CertifySettings(time_limit_s=60.0), focal_px=focal, threads=1)
        t0 = time.perf_counter()
        g2, status = sdp_bound(pc.rays1, pc.rays2)
        secs = time.perf_counter() - t0
        lb_px = float(np.arcsin(min(1.0, np.sqrt(max(g2, 0.0)) / 2.0))) * focal
        print(f"{pid:>12}{pc.num_used:>6}  {cert.status.name:<13}{cert.upper_bound_px(focal):>8.2f}"
              f"{lb_px:>11.2f}{secs:>8.3f}  {status}")


if __name__ == "__main__":
    main()
