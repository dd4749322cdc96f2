"""Engine test hooks (certinit._core) against independent oracles (tests/oracles.py).

Nothing is compared with the engine itself: every expected value comes from numpy / scipy (SLSQP, HiGHS) /
clarabel or a closed form derived independently (see the oracles module docstring).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import oracles as O
from certinit.synthetic import make_problem

core = pytest.importorskip("certinit._core")

KINDS = ["sideways", "forward", "pure_rotation", "planar", "facing", "general", "360"]


def _problem(kind, n, seed, noise_px=1.0):
    if kind == "360":
        return make_problem(kind, n, seed=seed, noise_rad=noise_px / 800.0)
    return make_problem(kind, n, seed=seed, noise_px=noise_px)


def _perturbed(R, rng, sigma):
    return O.rotmat(O.Rotation.from_matrix(R).as_rotvec() + rng.normal(size=3) * sigma)


# ------------------------------------------------------------------------------------------ exact errors
@pytest.mark.parametrize("kind", KINDS)
def test_exact_errors_vs_brute_force(kind):
    """_core.exact_errors vs (1) SLSQP over X from many starts plus the point at infinity (achieved values:
    the engine may never be above them by more than 1e-9) and (2) the closed-form conic-dual value (a proven
    lower bound that the primal meets): |engine − dual| ≤ 1e-9."""
    rng = np.random.default_rng(11)
    p = _problem(kind, 24, seed=3, noise_px=3.0)
    cases = [(p.R, p.c_unit if np.linalg.norm(p.c) > 0 else O.unit(rng.normal(size=3)))]
    cases.append((_perturbed(p.R, rng, 0.01), O.unit(p.c_unit + 0.05 * rng.normal(size=3))))
    cases.append((_perturbed(p.R, rng, 0.3), O.unit(rng.normal(size=3))))  # far from the truth: large errors
    for R, c in cases:
        eng = np.asarray(core.exact_errors(R, c, p.rays1, p.rays2))
        dual = O.error_dual(R, c, p.rays1, p.rays2)
        assert eng.shape == (p.n,)
        assert np.all(np.abs(eng - dual) <= 1e-9), (kind, np.max(np.abs(eng - dual)))
        sub = slice(0, 6)
        primal, _ = O.error_primal(R, c, p.rays1[sub], p.rays2[sub], thorough=True)
        assert np.all(eng[sub] <= primal + 1e-9), (kind, eng[sub] - primal)
        # the brute force is not far above the engine either (it converged): both meet the dual bound
        assert np.all(primal <= dual[sub] + 1e-9), (kind, primal - dual[sub])


def test_exact_errors_special_cases():
    rng = np.random.default_rng(2)
    v = O.unit(rng.normal(size=(6, 3)))
    c = O.unit(rng.normal(size=3))
    R = O.rotmat([0.2, -0.1, 0.3])
    # identical bearings after rotation (u = v): error 0 (point at infinity, or any depth)
    rays2 = v @ R.T
    assert np.max(np.abs(core.exact_errors(R, c, v, rays2))) <= 1e-12
    # exact noise-free correspondences: error 0
    X = v * rng.uniform(2, 5, size=(6, 1))
    rays2 = O.unit((X - c) @ R.T)
    assert np.max(core.exact_errors(R, c, v, rays2)) <= 1e-9
    # the mirrored point (behind camera 2) is NOT zero error: cheirality
    rays2m = -rays2
    e = np.asarray(core.exact_errors(R, c, v, rays2m))
    d = O.error_dual(R, c, v, rays2m)
    assert np.all(e > 0.1) and np.all(np.abs(e - d) <= 1e-9)
    # u near ±c
    for rays2x in (O.unit(np.tile(c, (6, 1)) + 1e-9 * rng.normal(size=(6, 3))) @ R.T,
                   O.unit(np.tile(-c, (6, 1)) + 1e-9 * rng.normal(size=(6, 3))) @ R.T):
        e = np.asarray(core.exact_errors(R, c, v, rays2x))
        d = O.error_dual(R, c, v, rays2x)
        assert np.all(np.isfinite(e)) and np.all(np.abs(e - d) <= 1e-9), (e, d)


def test_exact_errors_antipodal_bearings():
    """Regression: before engine commit 976676b the error of antipodal bearings (u = −v) came out as
    π/2 − 7.45e-9 instead of π/2 − O(1e-16) (acos-based angle near −1: an underestimate)."""
    rng = np.random.default_rng(2)
    v = O.unit(rng.normal(size=(6, 3)))
    c = O.unit(rng.normal(size=3))
    R = O.rotmat([0.2, -0.1, 0.3])
    rays2 = -v @ R.T
    e = np.asarray(core.exact_errors(R, c, v, rays2))
    # exact value: min(∠(v,u)/2, ∠(v,c)) — c must lie in cone(cap(v, ε)) since −K2 = K1 here
    u = O.unit(rays2 @ R)
    exact = np.minimum(0.5 * O.angle(v, u), O.angle(v, np.tile(c, (6, 1))))
    assert np.all(np.abs(e - exact) <= 1e-9), e - exact


# ------------------------------------------------------------------------------------------------ 2-D LP
def _lp_random_cases():
    rng = np.random.default_rng(7)
    cases = []
    for m in (1, 2, 3, 5, 10, 40, 200):
        for _ in range(25):
            A = rng.normal(size=(m, 2))
            b = rng.normal(size=m) * rng.choice([0.1, 1.0, 10.0])
            cases.append((A, b))
    return cases


def _lp_degenerate_cases():
    rng = np.random.default_rng(9)
    ang = np.array([0.0, 2.1, 4.2])
    cases = [(np.c_[np.cos(ang), np.sin(ang)], np.array([-1.00039043, 1.11411912, -0.12452998]))]
    # near-degenerate: lines through one point with tiny offsets (feasible region a point or empty)
    for off in (1e-3, 1e-6, -1e-6, -1e-3):
        for m in (3, 5, 20):
            ang = rng.uniform(0, 2 * np.pi, size=m)
            ang[: 3] = [0.0, 2.1, 4.2]  # normals surround the point: bounded region
            A = np.c_[np.cos(ang), np.sin(ang)]
            p0 = rng.normal(size=2)
            b = -A @ p0 + off
            cases.append((A, b))
    # nearly parallel thin slabs
    for w in (1e-2, 1e-7, -1e-7, -1e-2):
        A = np.array([[1.0, 1e-9], [-1.0, 1e-9], [0.3, 1.0]])
        b = np.array([0.5 * w, 0.5 * w, 3.0])
        cases.append((A, b))
    # duplicate and zero rows, unbounded regions clipped by the box
    cases.append((np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 0.0]]), np.array([1.0, 1.0, 0.5])))
    cases.append((np.array([[1.0, 0.0], [0.0, 0.0]]), np.array([1.0, -0.5])))
    cases.append((np.array([[1.0, 0.0]]), np.array([-2e6])))  # x ≥ 2e6: outside the box
    cases.append((np.array([[1.0, 0.0]]), np.array([-0.9e6])))  # x ≥ 0.9e6: inside the box
    cases.append((np.array([[1.0, 1.0], [-1.0, -1.0]]), np.array([0.0, 0.0])))  # a line
    cases.append((np.array([[1e-12, 1.0], [1e-12, -1.0]]), np.array([1e-9, 1e-9])))
    return cases


def _check_lp(cases):
    decided = 0
    for A, b in cases:
        feas, pt = core.lp2_feasible(np.ascontiguousarray(A), np.ascontiguousarray(b))
        ref = O.lp2_highs(A, b)
        if feas:
            pt = np.asarray(pt)
            # the returned point must really satisfy the system (relative to row scale) and the box
            slack = (A @ pt + b) / np.maximum(np.linalg.norm(A, axis=1), 1e-300)
            assert np.all(slack >= -1e-7 * max(1.0, np.max(np.abs(pt)))), (A, b, pt, slack.min())
            assert np.all(np.abs(pt) <= 1e6 * (1 + 1e-12))
        if ref.feasible is None:
            continue
        decided += 1
        assert bool(feas) == ref.feasible, (A.tolist(), b.tolist(), feas, ref.margin)
    return decided


def test_lp2_vs_highs_random():
    assert _check_lp(_lp_random_cases()) > 150
    # plain HiGHS status agrees on the random (well-conditioned) systems as well
    rng = np.random.default_rng(8)
    for _ in range(100):
        A = rng.normal(size=(8, 2))
        b = rng.normal(size=8)
        ref = O.lp2_highs(A, b)
        if ref.feasible is not None:
            assert O.lp2_highs_plain(A, b) == ref.feasible == bool(core.lp2_feasible(A, b)[0])


# Regression: before engine commit 976676b, lp2_feasible accepted three lines through a point shifted by −1e-6
# (HiGHS margin −1.0e-6) and returned a point violating two constraints by 1.5e-6 (box-scaled emptiness margin).
def test_lp2_vs_highs_near_degenerate():
    assert _check_lp(_lp_degenerate_cases()) > 10


# ------------------------------------------------------------------------------------- lens cuts / hull
def _lens_cases():
    rng = np.random.default_rng(3)
    cases = []
    for _ in range(60):
        v = O.unit(rng.normal(size=3))
        sep = rng.choice([0.01, 0.2, 1.0, 2.0, 3.0, 3.1])
        w = O.unit(v + sep * O.unit(rng.normal(size=3)))
        a = float(10 ** rng.uniform(-5, -0.3))
        b = float(a + 10 ** rng.uniform(-6, -0.5) * rng.choice([0, 1]))
        cases.append((v, w, a, b))
    # one cap inside the other, v ≈ w, v ≈ -w, radius ≥ 90°
    v = O.unit(np.array([0.3, -0.2, 0.9]))
    cases += [(v, O.unit(v + 1e-3 * np.array([1, 0, 0])), 0.01, 0.2), (v, v.copy(), 0.01, 0.02),
              (v, O.unit(-v + 1e-4 * np.array([0, 1, 0])), 0.01, 0.01), (v, O.unit(-v), 0.001, 0.002),
              (v, O.unit(np.array([1.0, 0, 0])), 1.6, 0.1), (v, O.unit(np.array([1.0, 0, 0])), 0.1, 1.5707)]
    return cases


def test_lens_cuts_vs_dense_sampling():
    """Every cut normal must be in the dual lens {n·v ≥ sin a, n·w ≥ sin b} (exact), and every densely sampled
    point of the hull must satisfy every cut."""
    rng = np.random.default_rng(4)
    n_cut_cases = 0
    for v, w, a, b in _lens_cases():
        cuts = np.asarray(core.lens_cuts(v, w, a, b)).reshape(-1, 3)
        if len(cuts) == 0:
            continue
        n_cut_cases += 1
        assert np.allclose(np.linalg.norm(cuts, axis=1), 1.0, atol=1e-9)
        assert np.all(cuts @ v >= math.sin(a) - 1e-9), (v, w, a, b, cuts @ v - math.sin(a))
        assert np.all(cuts @ w >= math.sin(b) - 1e-9), (v, w, a, b, cuts @ w - math.sin(b))
        pts = O.sample_hull(rng, v, w, a, b, 3000)
        assert np.min(pts @ cuts.T) >= -1e-10, (v, w, a, b, np.min(pts @ cuts.T))
    assert n_cut_cases > 30


def test_lens_no_constraint_cases():
    """Radius ≥ 90° or caps whose hull is not pointed (dual lens empty) give no cut and contain everything."""
    rng = np.random.default_rng(5)
    for v, w, a, b in _lens_cases():
        if O.hull_margin(v, w, O.unit(rng.normal(size=3)), a, b) != np.inf:
            continue
        assert len(np.asarray(core.lens_cuts(v, w, a, b)).reshape(-1, 3)) == 0, (v, w, a, b)
        for _ in range(20):
            assert core.hull_contains(v, w, O.unit(rng.normal(size=3)), a, b)


def test_hull_contains_vs_duality_and_sampling():
    rng = np.random.default_rng(6)
    checked = 0
    for v, w, a, b in _lens_cases():
        # points sampled in slightly shrunk caps are strictly inside the hull
        for t in O.sample_hull(rng, v, w, a * (1 - 1e-6), b * (1 - 1e-6), 200):
            g = O.hull_margin(v, w, t, a, b)
            assert g >= -1e-12
            if g > 1e-12:
                assert core.hull_contains(v, w, t, a, b), (v, w, t, a, b, g)
                checked += 1
        # random directions, some near the hull: compare with the dual margin when clearly decided
        ts = np.vstack([O.unit(rng.normal(size=(200, 3))),
                        O.unit(O.sample_hull(rng, v, w, a * 1.5 + 1e-4, b * 1.5 + 1e-4, 200))])
        for t in ts:
            g = O.hull_margin(v, w, t, a, b)
            if abs(g) > 1e-9:
                assert core.hull_contains(v, w, t, a, b) == (g > 0), (v.tolist(), w.tolist(), t.tolist(), a, b, g)
                checked += 1
    assert checked > 5000


# ----------------------------------------------------------------------------------- rotation radius
@pytest.mark.parametrize("centre,half_side", [
    ([0.0, 0.0, 0.0], 0.5), ([0.1, -0.2, 0.3], 0.05), ([1.0, 2.0, -1.5], 0.2), ([0.0, 0.0, 3.0], 0.1),
    ([2.5, 0.8, -1.0], 0.3), ([0.3, 0.3, 0.3], 1e-4), ([-0.7, 0.2, 0.1], 1e-6), ([np.pi, 0, 0], np.pi / 8),
])
def test_rotation_radius_vs_sampled_rotations(centre, half_side):
    rng = np.random.default_rng(1)
    pts = np.vstack([O.unit(rng.normal(size=(40, 3))), np.eye(3), O.unit(np.asarray(centre) + 1e-9)[None]])
    sampled = O.sampled_rotation_radius(np.asarray(centre), half_side, pts, n_random=3000)
    for pd in (True, False):
        bound = np.asarray(core.rotation_radius(np.asarray(centre, dtype=float), half_side, pts, pd))
        assert bound.shape == (len(pts),)
        assert np.all(bound >= sampled - 1e-12 * max(1.0, half_side)), (pd, np.min(bound - sampled))
    bound_pd = np.asarray(core.rotation_radius(np.asarray(centre, dtype=float), half_side, pts, True))
    # the point-dependent bound is meant to be no worse than the paper's √3·σ (Lemma 3.2)
    assert np.all(bound_pd <= np.sqrt(3) * half_side * (1 + 1e-9) + 1e-15)


# ---------------------------------------------------------------------------- fixed-rotation optimum
FIXED_CASES = [(k, s, j) for k in KINDS for s in (0, 1) for j in (0, 1)]
# Engine bug found by this oracle (see the final report): fixed_rotation_optimum returns a local optimum whose
# lo exceeds the exact cost of an explicit centre found by the oracle (360° data at the true and a perturbed
# rotation: engine [0.0752, 0.0752] vs an explicit centre with cost 9.1e-4; pure rotation: 2.31e-3 vs 1.76e-3).
_FIXED_KNOWN_BAD: set = set()  # fixed in the engine: unverified witnesses no longer raise lo


@pytest.mark.parametrize("kind,seed,j", [
    pytest.param(*c, marks=pytest.mark.xfail(strict=True, reason="engine bug: fixed_rotation_optimum lo/hi is a "
                                                                  "local optimum above an explicit better centre"))
    if c in _FIXED_KNOWN_BAD else c for c in FIXED_CASES])
def test_fixed_rotation_vs_socp(kind, seed, j):
    """Engine fixed-rotation [lo, hi] vs the clarabel SOCP bisection (+ dense centre search).

    Rigorous parts: the oracle's hi is the exact cost of an explicit centre, so engine lo ≤ oracle hi; the
    engine's witness centre has exact (dual) cost ≤ engine hi. Solver-accuracy parts: engine hi ≥ oracle lo
    (clean PrimalInfeasible answers only) and engine hi within 1e-6 relative of the oracle hi."""
    rng = np.random.default_rng(100 + seed)
    p = _problem(kind, 12, seed=seed)
    R = p.R if j == 0 else _perturbed(p.R, rng, 0.005)
    lo, hi, c, _cert = core.fixed_rotation_optimum(R, p.rays1, p.rays2)
    c = np.asarray(c)
    dense = O.fixed_rotation_dense(R, p.rays1, p.rays2, extra=[p.c_unit] if np.linalg.norm(p.c) > 0 else [])
    so = O.fixed_rotation_socp(R, p.rays1, p.rays2, c_start=dense.c)
    oracle_hi = min(so.hi, dense.value)
    assert lo <= hi
    assert O.cost_dual(R, c, p.rays1, p.rays2) <= hi * (1 + 1e-8) + 1e-13
    assert lo <= oracle_hi * (1 + 1e-12) + 1e-15, (lo, hi, oracle_hi)
    assert hi >= so.lo * (1 - 1e-12), (lo, hi, so.lo)
    assert hi <= oracle_hi * (1 + 1e-6) + 1e-12, (lo, hi, oracle_hi)


def test_fixed_rotation_pure_rotation_zero_baseline():
    """Zero baseline: every centre gives the point-at-infinity errors; the optimum is max_i ∠(v_i,u_i)/2 at most."""
    p = make_problem("pure_rotation", 10, seed=4, noise_px=0.0)
    lo, hi, c, _ = core.fixed_rotation_optimum(p.R, p.rays1, p.rays2)
    assert hi <= 1e-9 and lo <= hi
    assert O.cost_dual(p.R, np.asarray(c), p.rays1, p.rays2) <= 1e-9


# ---------------------------------------------------------------------------------- cube feasibility
@pytest.mark.parametrize("kind", [
    "sideways",
    "forward", "facing", "360", "planar"])
def test_cube_feasible_never_prunes_a_reachable_cube(kind):
    """A cube containing a rotation R whose fixed-rotation optimum (an explicit, oracle-verified centre) is ≤ eps
    must never be reported infeasible, in either mode, whatever the cube size or the position of R in it."""
    rng = np.random.default_rng(21)
    p = _problem(kind, 14, seed=2)
    rots = [p.R] + [_perturbed(p.R, rng, s) for s in (1e-3, 1e-2, 5e-2)]
    for R in rots:
        d = O.fixed_rotation_dense(R, p.rays1, p.rays2, n_dirs=800,
                                   extra=[p.c_unit] if np.linalg.norm(p.c) > 0 else [])
        eps = d.value * (1 + 1e-9) + 1e-12
        r = O.Rotation.from_matrix(R).as_rotvec()
        for half in (1e-6, 1e-4, 1e-3, 1e-2, 0.1):
            for _ in range(4):
                centre = r + rng.uniform(-1, 1, size=3) * half  # R lies in the cube
                for paper in (False, True):
                    ok = core.cube_feasible(centre, half, eps, p.rays1, p.rays2, paper)
                    assert ok, (kind, centre.tolist(), half, eps, paper)
            # R at a cube corner
            centre = r + half * rng.choice([-1.0, 1.0], size=3)
            assert core.cube_feasible(centre, half, eps, p.rays1, p.rays2, False)


# ------------------------------------------------------------------------------------------ LB at a limit
@pytest.mark.parametrize("kind", ["sideways", "forward", "planar", "general", "pure_rotation"])
def test_lower_bound_at_a_cube_limit_holds_against_an_independently_scored_pose(kind):
    """A search stopped by its cube budget leaves many live cubes; the bounding pass (docs/method.md §5 item 4:
    ancestors of the live cubes tested first, two covers) must still give a true lower bound. The optimum is at most
    the closed-form conic-dual cost of the pose a complete search returns (scored here, not by the engine), so every
    stopped search's LB must stay below that. On the kinds whose searches are still running at 20 000 cubes
    (general, pure rotation) the pass must also prove something (LB > 0) for some of them."""
    import certinit

    proven = 0
    for seed in (0, 1, 2):
        p = _problem(kind, 30, seed=seed)
        full = certinit.certify_relative_pose(p.rays1, p.rays2, threads=2, bound_extents=False, time_limit_s=60.0)
        R = np.asarray(full.rotation)
        c = O.pose_to_rc(R, np.asarray(full.translation))[1]
        optimum_at_most = O.cost_dual(R, O.unit(c), p.rays1, p.rays2)
        for budget in (3_000, 12_000, 20_000):
            stopped = certinit.certify_relative_pose(p.rays1, p.rays2, threads=2, bound_extents=False,
                                                     time_limit_s=60.0, max_cubes=budget)
            assert stopped.lower_bound_rad <= optimum_at_most * (1 + 1e-9), (seed, budget)
            if stopped.status.name == "CUBE_LIMIT" and stopped.lower_bound_rad > 0:
                proven += 1
    if kind in ("general", "pure_rotation"):
        assert proven > 0
