"""certinit.certify_relative_pose (the whole search) against independent computations.

Rigorous facts used (all values from tests/oracles.py, never from the engine):
* the cost of an explicit pose (ground truth, or the best pose of a dense rotation search) is an upper bound
  on the global optimum, so a certified lower bound may never exceed it;
* with status OPTIMAL, UB − LB ≤ max(gap_abs, gap_tol·UB) and LB ≤ optimum give UB ≤ (optimum + gap_abs)/(1 − gap_tol);
* the returned UB must equal the exact cost of the returned pose (closed-form dual and SLSQP brute force).
"""

from __future__ import annotations

import os

import numpy as np
import pytest

import oracles as O
from certinit.synthetic import make_problem

certinit = pytest.importorskip("certinit")
pytest.importorskip("certinit._core")

GAP_TOL = 0.01
GAP_ABS = 1e-9  # the API default


def _problem(kind, n, seed, noise_px):
    if kind == "360":
        return make_problem(kind, n, seed=seed, noise_rad=noise_px / 800.0)
    return make_problem(kind, n, seed=seed, noise_px=noise_px)


def _certify(p, **kw):
    kw.setdefault("time_limit_s", 30.0)
    kw.setdefault("threads", 1)
    return certinit.certify_relative_pose(p.rays1, p.rays2, gap_tol=GAP_TOL, gap_abs=GAP_ABS, **kw)


def _truth_cost(p):
    if np.linalg.norm(p.c) > 0:
        return O.cost_dual(p.R, p.c_unit, p.rays1, p.rays2)
    # zero baseline: every centre gives the point-at-infinity errors (any unit c is as good)
    return float(np.max(0.5 * O.angle(p.rays1, p.rays2 @ p.R)))


def _rot_err(Ra, Rb):
    return float(np.linalg.norm(O.Rotation.from_matrix(Ra.T @ Rb).as_rotvec()))


def _check_certificate(cert, p, upper_limit=None):
    """Checks shared by every run: bounds ordered, UB = exact cost of the returned pose, unit translation, gap."""
    R, c = O.pose_to_rc(cert.rotation, cert.translation)
    assert abs(np.linalg.norm(cert.translation) - 1.0) <= 1e-9
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.linalg.det(R) > 0
    assert np.allclose(cert.cam2_from_cam1.rotation.matrix(), R, atol=1e-12)
    assert np.allclose(cert.cam2_from_cam1.translation, cert.translation, atol=1e-12)
    dual = O.error_dual(R, c, p.rays1, p.rays2)
    assert cert.errors_rad.shape == (p.n,)
    assert np.all(np.abs(cert.errors_rad - dual) <= 1e-9), np.max(np.abs(cert.errors_rad - dual))
    assert cert.upper_bound_rad == pytest.approx(float(np.max(cert.errors_rad)), abs=0, rel=0)
    assert abs(cert.upper_bound_rad - float(np.max(dual))) <= 1e-9
    assert 0.0 <= cert.lower_bound_rad <= cert.upper_bound_rad
    assert cert.gap_rad == pytest.approx(cert.upper_bound_rad - cert.lower_bound_rad, abs=1e-15)
    truth = _truth_cost(p)
    assert cert.lower_bound_rad <= truth * (1 + 1e-12) + 1e-15, (cert.lower_bound_rad, truth)
    if cert.status == certinit.CertificateStatus.OPTIMAL:
        assert cert.gap_rad <= max(GAP_ABS, GAP_TOL * cert.upper_bound_rad) * (1 + 1e-9) + 1e-15
        lim = truth if upper_limit is None else min(truth, upper_limit)
        assert cert.upper_bound_rad <= (lim + GAP_ABS) / (1 - GAP_TOL) * (1 + 1e-12), (cert.upper_bound_rad, lim)
    return R, c


# --------------------------------------------------------------------------------- global vs dense search
@pytest.mark.parametrize("kind,n,seed", [("360", 8, 1), ("forward", 10, 2), ("facing", 10, 1), ("general", 10, 3)])
def test_global_bounds_vs_dense_rotation_search(kind, n, seed):
    """LB ≤ best pose of a dense rotation search (around the truth and around the engine's pose, each rotation
    scored by its fixed-rotation optimum over a dense set of centres, then polished) ≤ UB·(1+gap)."""
    p = _problem(kind, n, seed, 1.0)
    cert = _certify(p)
    assert cert.gap_reached, cert.status  # OPTIMAL, or AMBIGUOUS with its gap closed
    rv_truth = O.Rotation.from_matrix(p.R).as_rotvec()
    rv_eng = O.Rotation.from_matrix(cert.rotation).as_rotvec()
    dense = O.global_dense_search(p.rays1, p.rays2, [rv_truth, rv_eng], radius=0.03, n_samples=30, n_dirs=300,
                                  polish=1, polish_iters=120)
    # the dense value is achieved by an explicit pose: the certified LB may never exceed it
    assert cert.lower_bound_rad <= dense.value * (1 + 1e-12) + 1e-15, (cert.lower_bound_rad, dense.value)
    _check_certificate(cert, p, upper_limit=dense.value)


# ------------------------------------------------------------------------------------ noise-free data
@pytest.mark.parametrize("kind", ["sideways", "forward", "facing", "planar", "360", "general", "pure_rotation"])
def test_noise_free_recovers_ground_truth(kind):
    p = _problem(kind, 20, 5, 0.0)
    cert = _certify(p)
    assert cert.gap_reached, cert.status  # pure rotation: AMBIGUOUS in translation, the gap closed
    assert cert.upper_bound_rad <= 1e-9
    R, c = _check_certificate(cert, p)
    assert _rot_err(R, p.R) <= 1e-6, _rot_err(R, p.R)
    if kind != "pure_rotation":
        assert float(O.angle(c, p.c_unit)) <= 1e-5, (c, p.c_unit)  # not the mirrored (-c) solution


# ----------------------------------------------------------------------------------- configurations
CONFIGS = [("sideways", 30, 0.5), ("forward", 30, 0.5), ("facing", 30, 0.5), ("planar", 20, 0.5), ("360", 40, 0.5),
           ("general", 30, 0.5), ("pure_rotation", 30, 0.5)]


@pytest.mark.parametrize("kind,n,noise", CONFIGS)
def test_configurations_sound_and_in_front(kind, n, noise):
    """Noisy sideways / forward / cameras-facing / planar / 360° / general / pure-rotation pairs: the certificate is
    consistent with the ground truth (LB ≤ cost of the true pose, UB ≤ it within the gap), UB equals the SLSQP
    brute-force recomputation for the returned pose, and the triangulated points are in front of both cameras."""
    p = _problem(kind, n, 7, noise)
    cert = _certify(p)
    assert cert.gap_reached, cert.status  # OPTIMAL, or AMBIGUOUS with its gap closed
    R, c = _check_certificate(cert, p)
    # brute-force recomputation of the errors of the returned pose on a subset (SLSQP over X)
    idx = np.r_[np.argsort(cert.errors_rad)[-4:], np.arange(4)]
    primal, pts = O.error_primal(R, c, p.rays1[idx], p.rays2[idx])
    assert np.all(cert.errors_rad[idx] <= primal + 1e-9), (cert.errors_rad[idx] - primal)
    assert np.all(primal <= cert.errors_rad[idx] + 1e-9), (primal - cert.errors_rad[idx])
    d1, d2 = O.depths_in_front(R, c, p.rays1[idx], p.rays2[idx], pts)
    assert np.all(d1 > 0) and np.all(d2 > 0), (d1, d2)
    # the whole set, by linear (least-squares) triangulation at the returned pose, for correspondences whose
    # parallax is large against the error level (there the LS point is close to the L∞-optimal one): in front
    u = p.rays2 @ R
    parallax = O.angle(p.rays1, u)
    for i in np.flatnonzero(parallax >= 20 * cert.upper_bound_rad):
        A = np.c_[p.rays1[i], -u[i]]
        lam, mu = np.linalg.lstsq(A, c, rcond=None)[0]
        assert lam > 0 and mu > 0, (i, lam, mu, parallax[i])
    # sanity: close to the truth (noise of 0.5 px ~ 6e-4 rad)
    assert _rot_err(R, p.R) <= 0.05


def test_outliers_sound():
    """With 10 % outliers the L∞ optimum is large; the certificate must still be sound whatever the status."""
    p = make_problem("sideways", 20, seed=3, noise_px=0.5, outlier_ratio=0.1)
    cert = _certify(p, time_limit_s=10.0)
    _check_certificate(cert, p)
    assert cert.upper_bound_rad > 1e-3  # outliers cannot be fitted at noise level


# ---------------------------------------------------------------------------------------- threads
@pytest.mark.parametrize("mode", ["default", "paper"])
def test_threads_give_identical_results(mode):
    p = _problem("forward", 30, 4, 0.5)
    a = _certify(p, threads=1, mode=mode)
    b = _certify(p, threads=2, mode=mode)
    assert a.status == b.status == certinit.CertificateStatus.OPTIMAL
    assert a.upper_bound_rad == b.upper_bound_rad
    assert a.lower_bound_rad == b.lower_bound_rad
    assert np.array_equal(a.rotation, b.rotation) and np.array_equal(a.translation, b.translation)
    assert np.array_equal(a.errors_rad, b.errors_rad)
    assert a.stats.cubes_tested == b.stats.cubes_tested
    assert [ph.tested for ph in a.stats.phases] == [ph.tested for ph in b.stats.phases]
    _check_certificate(a, p)


# ------------------------------------------------------------------------------------- input checks
def test_input_checks():
    p = _problem("sideways", 12, 1, 0.5)
    r1, r2 = p.rays1, p.rays2
    IE = certinit.InputError
    assert issubclass(IE, ValueError) and issubclass(certinit.TooFewCorrespondencesError, IE)
    with pytest.raises(IE):
        certinit.certify_relative_pose(r1[:, :2], r2[:, :2])
    with pytest.raises(IE):
        certinit.certify_relative_pose(r1, r2[:-1])
    with pytest.raises(IE):
        certinit.certify_relative_pose(r1.ravel(), r2.ravel())
    for bad in (np.nan, np.inf, -np.inf):
        x = r1.copy()
        x[3, 1] = bad
        with pytest.raises(IE):
            certinit.certify_relative_pose(x, r2)
        with pytest.raises(IE):
            certinit.certify_relative_pose(r1, x)
    z = r2.copy()
    z[2] = 0.0
    with pytest.raises(IE):
        certinit.certify_relative_pose(r1, z)
    with pytest.raises(certinit.TooFewCorrespondencesError):
        certinit.certify_relative_pose(r1[:4], r2[:4])
    # non-unit rays: rejected with normalize=False, normalised (same answer as unit input) with normalize=True
    s = np.linspace(0.5, 3.0, len(r1))[:, None]
    with pytest.raises(IE):
        certinit.certify_relative_pose(r1 * s, r2, normalize=False, time_limit_s=5)
    a = certinit.certify_relative_pose(r1 * s, r2 * 2.0, normalize=True, time_limit_s=10, threads=1)
    b = certinit.certify_relative_pose(r1, r2, time_limit_s=10, threads=1)
    # The normalised scaled rays differ from the unit ones in the last bit (1.1e-16 here), and the search is
    # path-dependent: such a perturbation may change which cube centre gives the best pose, so the two upper bounds
    # agree within the certified gap, not bit for bit (measured: 4.69047e-4 against 4.69044e-4 rad). What holds is
    # that both are certificates of the same optimum: each one's bracket contains the other's upper bound.
    assert a.status == b.status == certinit.CertificateStatus.OPTIMAL
    assert a.lower_bound_rad <= b.upper_bound_rad * (1 + 1e-12) and b.lower_bound_rad <= a.upper_bound_rad * (1 + 1e-12)
    for cert in (a, b):
        R, c = O.pose_to_rc(cert.rotation, cert.translation)
        assert abs(cert.upper_bound_rad - O.cost_dual(R, c, r1, r2)) <= 1e-9
    # exactly 5 correspondences are accepted and give a sound certificate (whatever its status)
    c5 = certinit.certify_relative_pose(r1[:5], r2[:5], time_limit_s=3, threads=1)
    assert c5.num_correspondences == 5
    assert 0 <= c5.lower_bound_rad <= c5.upper_bound_rad
    R, c = O.pose_to_rc(c5.rotation, c5.translation)
    assert abs(c5.upper_bound_rad - O.cost_dual(R, c, r1[:5], r2[:5])) <= 1e-9


# ------------------------------------------------------------------------ medium problems vs pycolmap
@pytest.mark.parametrize("kind,n", [("sideways", 100), ("360", 200)])
def test_medium_problem_bounds_vs_pycolmap_pose(kind, n):
    """The certified LB may not exceed the exact L∞ cost (closed-form dual) of pycolmap's RANSAC + refined pose,
    nor that of the true pose; the certified UB is at most pycolmap's cost within the gap."""
    pycolmap = pytest.importorskip("pycolmap")
    p = _problem(kind, n, 0, 0.5)
    cert = _certify(p, threads=None)
    opts = pycolmap.RANSACOptions()
    opts.max_error = 4.0 / 800.0  # ray overload: angular threshold in radians
    opts.random_seed = 0
    est = pycolmap.estimate_relative_pose(p.rays1, p.rays2, opts)
    assert est is not None
    pose = pycolmap.refine_relative_pose(est["cam2_from_cam1"], p.rays1, p.rays2, est["inlier_mask"])["cam2_from_cam1"]
    Rp, cp = O.pose_to_rc(pose.rotation.matrix(), pose.translation)
    colmap_cost = O.cost_dual(Rp, O.unit(cp), p.rays1, p.rays2)
    assert cert.lower_bound_rad <= colmap_cost * (1 + 1e-12), (cert.lower_bound_rad, colmap_cost)
    _check_certificate(cert, p, upper_limit=colmap_cost)


def test_large_error_pair_closes_its_gap():
    """A generated-project pair whose L∞ optimum is ~0.0125 rad (tests/data/large_error_pair.txt): the polyhedral
    cuts alone leave a slack above the 1 % gap there (it once ran into every limit with LB 0); with the lazy
    exact-hull cuts on the cubes everything else keeps it must close the gap well inside a cube budget. The
    returned UB is the dual oracle's exact cost of the returned pose, and the ground truth being unknown, the LB
    is checked against the cost of pycolmap's RANSAC estimate."""
    data = np.loadtxt(os.path.join(os.path.dirname(__file__), "data", "large_error_pair.txt"))
    r1, r2 = data[:, :3], data[:, 3:]
    cert = certinit.certify_relative_pose(r1, r2, gap_tol=GAP_TOL, gap_abs=GAP_ABS, time_limit_s=60.0,
                                          threads=1, max_cubes=1_000_000)
    assert cert.gap_reached, (cert.status, cert.stats.cubes_tested)
    R, c = O.pose_to_rc(cert.rotation, cert.translation)
    dual = O.error_dual(R, c, r1, r2)
    assert abs(cert.upper_bound_rad - float(np.max(dual))) <= 1e-9
    assert cert.gap_rad <= GAP_TOL * cert.upper_bound_rad * (1 + 1e-9)
    assert 0.011 < cert.upper_bound_rad < 0.014
    import pycolmap
    est = pycolmap.estimate_relative_pose(r1, r2, pycolmap.RANSACOptions(max_error=0.05, random_seed=0))
    if est is not None:
        Rp, cp = O.pose_to_rc(est["cam2_from_cam1"].rotation.matrix(), est["cam2_from_cam1"].translation)
        assert cert.lower_bound_rad <= float(np.max(O.error_dual(Rp, cp, r1, r2))) * (1 + 1e-12)
