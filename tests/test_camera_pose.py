"""Certified camera pose (issue 4) against independent computations (tests/pose_oracles.py)."""

from __future__ import annotations

import numpy as np
import pycolmap
import pytest
from scipy.spatial.transform import Rotation

import certinit
from certinit import _core
from oracles import cube_rotations
from pose_oracles import camera_errors, fixed_rotation_socp, synthetic_pose


def _pose(R, C):
    return pycolmap.Rigid3d(pycolmap.Rotation3d(R), -R @ C)


def test_exact_errors_match_the_definition():
    rng = np.random.default_rng(0)
    for kind in ("perspective", "360"):
        X, rays, R, C = synthetic_pose(rng, 30, kind=kind, outliers=3)
        R2 = Rotation.from_rotvec(rng.normal(scale=0.1, size=3)).as_matrix() @ R
        C2 = C + rng.normal(scale=0.1, size=3)
        got = certinit.camera_pose_errors(_pose(R2, C2), X, rays)
        np.testing.assert_allclose(got, camera_errors(R2, C2, X, rays), atol=1e-13)


@pytest.mark.parametrize("seed", range(6))
def test_fixed_rotation_optimum_matches_clarabel_socp(seed):
    rng = np.random.default_rng(seed)
    X, rays, R, C = synthetic_pose(rng, 8 + 10 * seed, kind="360" if seed % 3 == 2 else "perspective",
                                   outliers=seed % 2)
    Rp = Rotation.from_rotvec(rng.normal(scale=0.02, size=3)).as_matrix() @ R
    e_engine, c_engine = _core.camera_fixed_rotation_optimum(Rp, X, rays)
    e_oracle, _ = fixed_rotation_socp(Rp, X, rays)
    # The engine's value is achieved by its centre ...
    assert camera_errors(Rp, np.asarray(c_engine), X, rays).max() == pytest.approx(e_engine, abs=1e-12)
    # ... and both are the same optimum (both are achieved values, so neither may be much lower).
    assert e_engine <= e_oracle * (1 + 1e-6) + 1e-12
    assert e_oracle <= e_engine * (1 + 1e-6) + 1e-12


def _check_certificate(cert, X, rays):
    e = camera_errors(cert.rotation, cert.centre, X, rays)
    assert e.max() == pytest.approx(cert.upper_bound_rad, abs=1e-12)
    assert e.max() < np.pi / 2  # every point in front of the camera
    np.testing.assert_allclose(cert.rotation @ cert.centre + cert.translation, 0, atol=1e-9)
    assert 0 <= cert.lower_bound_rad <= cert.upper_bound_rad


@pytest.mark.parametrize("n,kind,outliers,seed", [(4, "perspective", 0, 0), (5, "perspective", 0, 1),
                                                  (8, "360", 0, 2), (10, "perspective", 1, 3),
                                                  (6, "360", 1, 4), (9, "planar", 0, 5)])
def test_global_optimum_against_dense_rotation_search(n, kind, outliers, seed):
    """LB ≤ every sampled rotation's fixed-rotation optimum (oracle SOCP); UB within the gap of the samples."""
    rng = np.random.default_rng(100 + seed)
    X, rays, R, C = synthetic_pose(rng, n, kind=kind, outliers=outliers)
    cert = certinit.certify_camera_pose(X, rays, gap_tol=0.01, time_limit_s=60)
    assert cert.status is certinit.CertificateStatus.OPTIMAL
    _check_certificate(cert, X, rays)
    r0 = Rotation.from_matrix(cert.rotation).as_rotvec()
    samples = [r0 + rng.normal(scale=s, size=3) for s in (1e-4, 1e-3, 1e-2, 3e-2) for _ in range(6)]
    samples += [Rotation.from_matrix(R).as_rotvec()] + list(Rotation.random(6, random_state=rng).as_rotvec())
    best = np.inf
    for rv in samples:
        Rs = Rotation.from_rotvec(rv).as_matrix()
        e, _ = fixed_rotation_socp(Rs, X, rays, rel_tol=1e-7, c_start=cert.centre)
        assert e >= cert.lower_bound_rad * (1 - 1e-9), f"sample beats the certified lower bound: {e} < LB"
        best = min(best, e)
    assert cert.upper_bound_rad <= best / (1 - 0.01) * (1 + 1e-9)


def test_cube_test_never_prunes_a_cube_holding_a_pose_of_that_cost():
    """For random cubes and rotations inside them (corners, faces, interior), the cube test at that rotation's
    achieved fixed-rotation cost (oracle SOCP) is never 'pruned', with either bound."""
    rng = np.random.default_rng(7)
    checked = pruned_lower = 0
    for trial in range(25):
        X, rays, R, C = synthetic_pose(rng, 5 + trial % 10, kind="360" if trial % 4 == 0 else "perspective",
                                       outliers=trial % 3 == 0)
        r_true = Rotation.from_matrix(R).as_rotvec()
        for _ in range(3):
            half = 10 ** rng.uniform(-4, -0.7)
            centre = r_true + rng.uniform(-1.5, 1.5, size=3) * half * rng.uniform(0, 1)
            for rv in cube_rotations(rng, centre, half, 2)[[0, 13, 26, 27]]:
                Rs = Rotation.from_rotvec(rv).as_matrix()
                # An achieved cost (≥ the optimum for Rs), so a valid level however loose the tolerance.
                e, _ = fixed_rotation_socp(Rs, X, rays, rel_tol=1e-6)
                for bound in ("first", "zeroth"):
                    out = _core.camera_cube_test(centre, half, e * (1 + 1e-9) + 1e-14, X, rays, bound)
                    assert out != "pruned", f"trial {trial} {bound}: pruned a cube holding a rotation of cost {e}"
                    checked += 1
                    # The same cube at a clearly lower level is often proven empty (the test is not vacuous).
                    if _core.camera_cube_test(centre, half, 0.3 * e, X, rays, bound) == "pruned":
                        pruned_lower += 1
    assert checked >= 500
    assert pruned_lower > 0.2 * checked


@pytest.mark.parametrize("kind,n", [("perspective", 4), ("perspective", 12), ("360", 30)])
def test_noise_free_data_gives_the_true_pose(kind, n):
    rng = np.random.default_rng(n)
    X, rays, R, C = synthetic_pose(rng, n, noise_rad=0.0, kind=kind)
    cert = certinit.certify_camera_pose(X, rays)
    assert cert.upper_bound_rad < 1e-7
    assert np.degrees(np.arccos(np.clip((np.trace(cert.rotation.T @ R) - 1) / 2, -1, 1))) < 1e-4
    np.testing.assert_allclose(cert.centre, C, atol=1e-5)


def test_zeroth_and_first_order_agree_on_the_optimum():
    rng = np.random.default_rng(42)
    X, rays, R, C = synthetic_pose(rng, 10)
    first = certinit.certify_camera_pose(X, rays, gap_tol=0.05)
    zeroth = certinit.certify_camera_pose(X, rays, gap_tol=0.05, bound="zeroth", time_limit_s=60)
    assert first.status is zeroth.status is certinit.CertificateStatus.OPTIMAL
    assert max(first.lower_bound_rad, zeroth.lower_bound_rad) <= min(first.upper_bound_rad, zeroth.upper_bound_rad)
    assert first.stats.cubes_tested * 5 < zeroth.stats.cubes_tested


def test_threads_do_not_change_the_result():
    rng = np.random.default_rng(5)
    X, rays, R, C = synthetic_pose(rng, 25, outliers=1)
    a = certinit.certify_camera_pose(X, rays, threads=1)
    b = certinit.certify_camera_pose(X, rays, threads=2)
    assert a.upper_bound_rad == b.upper_bound_rad and a.lower_bound_rad == b.lower_bound_rad
    assert a.stats.cubes_tested == b.stats.cubes_tested
    np.testing.assert_array_equal(a.rotation, b.rotation)


def test_initial_pose_and_limits():
    rng = np.random.default_rng(9)
    X, rays, R, C = synthetic_pose(rng, 40)
    cert = certinit.certify_camera_pose(X, rays, initial_pose=_pose(R, C))
    assert cert.stats.initial_upper_bound_rad <= camera_errors(R, C, X, rays).max() + 1e-12
    limited = certinit.certify_camera_pose(X, rays, max_cubes=10, gap_tol=1e-4)
    assert limited.status is certinit.CertificateStatus.CUBE_LIMIT
    _check_certificate(limited, X, rays)
    # A bound proven with a small budget is still below what a full search proves as the optimum's floor.
    assert limited.lower_bound_rad <= cert.upper_bound_rad


def test_input_errors_are_one_line_and_named():
    rng = np.random.default_rng(1)
    X, rays, _, _ = synthetic_pose(rng, 6)
    with pytest.raises(certinit.TooFewCorrespondencesError, match="at least 4"):
        certinit.certify_camera_pose(X[:3], rays[:3])
    with pytest.raises(certinit.InputError, match="points3D has 1 non-finite"):
        Xb = X.copy()
        Xb[2, 1] = np.nan
        certinit.certify_camera_pose(Xb, rays)
    with pytest.raises(certinit.InputError, match="rows but rays has"):
        certinit.certify_camera_pose(X, rays[:5])
    with pytest.raises(certinit.InputError, match="bound must be"):
        certinit.certify_camera_pose(X, rays, bound="second")
    with pytest.raises(certinit.InputError, match=r"shape \(N, 3\)"):
        certinit.certify_camera_pose(X[:, :2], rays)
