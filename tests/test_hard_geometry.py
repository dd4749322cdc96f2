"""Issue 11's degenerate families (clustered, collinear, narrow field, tiny baseline, planar, outliers): the whole
search against an independent dense rotation search (tests/oracles.py), with the coupled test at the sizes the
engine raises it to and, as a stress, at far larger cubes than it would choose. Never the engine against itself.

Facts used: the dense search's value is the cost of an explicit pose, so no certified lower bound may exceed
it; with status OPTIMAL, UB ≤ (value + gap_abs)/(1 − gap_tol).
"""

from __future__ import annotations


import numpy as np
import pytest

import oracles as O
from certinit.synthetic import make_problem

certinit = pytest.importorskip("certinit")
pytest.importorskip("certinit._core")

# A 5 % gap keeps the degenerate families to seconds each (the checks below use the same tolerance).
GAP_TOL = 0.05
GAP_ABS = 1e-9

FAMILIES = {
    "eighth": ("sideways", dict(fov_deg=60.0, patch=0.125)),
    "collinear": ("sideways", dict(fov_deg=60.0, line_width_px=3.0)),
    "fov20": ("sideways", dict(fov_deg=20.0)),
    "tiny-baseline": ("sideways", dict(fov_deg=60.0, baseline=0.05)),
    "planar": ("planar", dict(fov_deg=60.0)),
    "outliers": ("sideways", dict(fov_deg=60.0, outlier_ratio=0.2)),
}


def _check_against_dense(p, cert, n_samples=16, polish_iters=60):
    rv_truth = O.Rotation.from_matrix(p.R).as_rotvec()
    rv_eng = O.Rotation.from_matrix(cert.rotation).as_rotvec()
    dense = O.global_dense_search(p.rays1, p.rays2, [rv_truth, rv_eng], radius=0.05, n_samples=n_samples,
                                  n_dirs=200, polish=1, polish_iters=polish_iters)
    assert cert.lower_bound_rad <= dense.value * (1 + 1e-12) + 1e-15, (cert.lower_bound_rad, dense.value)
    R, c = O.pose_to_rc(cert.rotation, cert.translation)
    assert abs(cert.upper_bound_rad - O.cost_dual(R, c, p.rays1, p.rays2)) <= 1e-9
    # the returned pose's errors by brute force (SLSQP over the points) on its worst and two other correspondences,
    # their points in front of both cameras
    idx = np.r_[np.argsort(cert.errors_rad)[-3:], [0, 1]]
    primal, pts = O.error_primal(R, c, p.rays1[idx], p.rays2[idx])
    assert np.all(np.abs(primal - cert.errors_rad[idx]) <= 1e-9), primal - cert.errors_rad[idx]
    d1, d2 = O.depths_in_front(R, c, p.rays1[idx], p.rays2[idx], pts)
    assert np.all(d1 > 0) and np.all(d2 > 0), (d1, d2)
    if cert.status == certinit.CertificateStatus.OPTIMAL:
        assert cert.upper_bound_rad <= (dense.value + GAP_ABS) / (1 - GAP_TOL) * (1 + 1e-12)


@pytest.mark.parametrize("family,coupled", [(f, "engine") for f in sorted(FAMILIES)]
                         + [(f, "stress") for f in ("eighth", "collinear", "outliers")]
                         + [(f, "prefix") for f in ("eighth", "collinear", "outliers")])
def test_degenerate_family_vs_dense_search(family, coupled):
    """'engine': the coupled test where the engine puts it (raised for large levels / many live cubes);
    'stress': on every kept cube of half-side ≤ 0.2 rad, where its second-order terms are large;
    'prefix': the prefix's coupled test alone on kept cubes above the coupled depths up to 0.2 rad (off by
    default: `prefix_coupled_max_half`)."""
    kind, kw = FAMILIES[family]
    p = make_problem(kind, 10, seed=3, focal_px=800.0, noise_px=1.0, **kw)
    abl = {"stress": {"coupled_max_half": 0.2}, "prefix": {"prefix_coupled_max_half": 0.2}}.get(coupled)
    cert = certinit.certify_relative_pose(p.rays1, p.rays2, gap_tol=GAP_TOL, gap_abs=GAP_ABS, time_limit_s=30.0,
                                          region_factor=0.0, _ablation=abl)
    assert cert.status == certinit.CertificateStatus.OPTIMAL, cert
    if coupled == "prefix":
        # it ran, and pruned, above the coupled depths: the coupled test's cap is 0.035 rad at levels below 1e-2 rad
        # (eighth, collinear: ~1e-3) and 0.05 above (outliers: 0.016); with the default settings no cube above the
        # cap is pruned by a coupled test
        cap = 0.05 if cert.upper_bound_rad >= 1e-2 else 0.035
        assert sum(ph.pruned_coupled for ph in cert.stats.phases if ph.half_side_rad > cap) > 0
    if coupled == "engine" and family in ("eighth", "fov20"):
        # these pairs take the path where coarse depths that prune nothing are split untested: it is checked here
        assert sum(ph.split_untested for ph in cert.stats.phases) > 0
    _check_against_dense(p, cert)


def test_raised_coupled_limit_changes_work_not_bounds():
    """A 20 %-outlier pair (level ≫ 1e-2 rad: the raised coupled limit applies) certified with and without the
    raise: both sound against the dense search, both reach the gap, and their optima agree within it."""
    kind, kw = FAMILIES["outliers"]
    p = make_problem(kind, 30, seed=1, focal_px=800.0, noise_px=0.5, **kw)
    runs = [certinit.certify_relative_pose(p.rays1, p.rays2, gap_tol=GAP_TOL, time_limit_s=20.0,
                                           region_factor=0.0, _ablation={"coupled_level_scale": s})
            for s in (0.0, 1.0 / 0.75)]
    for cert in runs:
        assert cert.status == certinit.CertificateStatus.OPTIMAL
        _check_against_dense(p, cert)
    a, b = runs
    assert a.lower_bound_rad <= b.upper_bound_rad and b.lower_bound_rad <= a.upper_bound_rad


def test_outliers_far_from_the_optimum_are_pruned_in_the_gap_stage():
    """10 % outliers, N = 200 (more than the cube test's 64-correspondence prefix): far from the optimum other
    outliers are violated than those the prefix, sorted at the best pose, holds. Without the gap stage's
    violated-first retest this pair kept cubes of exact centre cost 0.37 rad against a level of 0.208 rad and ran
    into every limit (docs/method.md §7). A cube limit, not a clock, bounds the run."""
    p = make_problem("sideways", 200, seed=0, focal_px=800.0, noise_px=0.5, fov_deg=60.0, outlier_ratio=0.1)
    cert = certinit.certify_relative_pose(p.rays1, p.rays2, gap_tol=0.01, gap_abs=GAP_ABS, region_factor=0.0,
                                          max_cubes=400_000, time_limit_s=300.0, threads=2)
    assert cert.status == certinit.CertificateStatus.OPTIMAL, (cert.status, cert.stats.cubes_tested)
    # a lighter dense search than the families' (N = 200): fewer samples around the truth and the engine's pose
    _check_against_dense(p, cert, n_samples=4, polish_iters=20)


def test_outliers_above_the_retest_size_are_pruned_at_large_levels():
    """10 % outliers, N = 300 (above RETEST_MAX_N = 256, where the per-depth switch governs the retest): at levels of
    outliers (≥ 1e-2 rad; this pair's optimum is ~0.23 rad) the gap stage retests far cubes at every depth. Without
    it this pair ran into a 2 M cube limit (34 s); a cube limit of 400 000, not a clock, bounds the run."""
    p = make_problem("sideways", 300, seed=2, focal_px=800.0, noise_px=0.5, fov_deg=60.0, outlier_ratio=0.1)
    cert = certinit.certify_relative_pose(p.rays1, p.rays2, gap_tol=0.01, gap_abs=GAP_ABS, region_factor=0.0,
                                          max_cubes=400_000, time_limit_s=300.0, threads=2)
    assert cert.status == certinit.CertificateStatus.OPTIMAL, (cert.status, cert.stats.cubes_tested)
    assert cert.upper_bound_rad >= 1e-2
    _check_against_dense(p, cert, n_samples=4, polish_iters=20)
