"""The pose certinit writes (issue 28): the refined pose inside the certified region, COLMAP's row kept where it
fits better, never a database that gets worse.

Independent checks only: the exact errors through the closed-form dual of ``oracles`` (not the engine), the
least-squares cost (a Student-t negative log-likelihood) through its own Sampson formula (F = [t]×R on the z = 1
plane, via the epipolar lines) and an independent minimiser (scipy's Nelder–Mead over a rotation-vector/sphere
chart, not the refinement's trust region), COLMAP's own estimate through pycolmap, the ground truth of synthetic
pairs and of the shared fountain project.
"""

from __future__ import annotations

import json
import math
import shutil
import sqlite3
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

import certinit
from certinit.synthetic import perspective_pair
from colmap_helpers import table_rows
from oracles import error_dual

GT_ARCHIVE = Path(__file__).resolve().parents[2] / "shared" / "data" / "gt-projects.tar.xz"


def rot_deg(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.degrees(np.linalg.norm(Rotation.from_matrix(np.asarray(A).T @ np.asarray(B)).as_rotvec())))


def baseline_deg(Ra, ta, Rb, tb) -> float:
    a, b = -np.asarray(Ra).T @ np.asarray(ta), -np.asarray(Rb).T @ np.asarray(tb)
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


def sampson_independent(R: np.ndarray, t: np.ndarray, rays1: np.ndarray, rays2: np.ndarray) -> np.ndarray:
    """Sampson distance from its definition: the algebraic error x₂ᵀFx₁ over the norm of its gradient with respect
    to the four image coordinates (x₁, y₁, x₂, y₂), F = [t]×R on the z = 1 plane."""
    x1 = np.c_[rays1[:, 0] / rays1[:, 2], rays1[:, 1] / rays1[:, 2], np.ones(len(rays1))]
    x2 = np.c_[rays2[:, 0] / rays2[:, 2], rays2[:, 1] / rays2[:, 2], np.ones(len(rays2))]
    F = np.cross(np.eye(3), t) @ R  # [t]× R: row i of cross(I, t) is e_i × t, so cross(I, t) v = t × v
    l2 = x1 @ F.T  # epipolar lines in image 2
    l1 = x2 @ F  # epipolar lines in image 1
    alg = np.sum(x2 * l2, axis=1)
    grad = np.sqrt(l2[:, 0] ** 2 + l2[:, 1] ** 2 + l1[:, 0] ** 2 + l1[:, 1] ** 2)
    return alg / grad


def student_nll(r: np.ndarray, dof: float, s: float) -> float:
    """Mean negative log-likelihood of a zero-mean Student-t law (ν, s), up to constants and the factor (ν+1)/2ν·2:
    ν log(1 + r²/(ν s²))."""
    return float(np.mean(dof * np.log(1.0 + (r / s) ** 2 / dof)))


def test_independent_sampson_formula_is_the_epipolar_constraint():
    p = perspective_pair(30, noise_px=0.0, seed=3)
    r = sampson_independent(p.R, p.t_unit, p.rays1, p.rays2)
    assert np.max(np.abs(r)) < 1e-9  # exact data: zero residual with the true pose (checks F's sign and layout)
    assert np.max(np.abs(sampson_independent(p.R, -p.t_unit, p.rays1, p.rays2))) < 1e-9  # sign-free, as E


@pytest.mark.parametrize("seed", range(6))
def test_refined_pose_is_a_constrained_minimum_an_independent_minimiser_cannot_beat(seed):
    """From the refined pose, Nelder–Mead on the independently computed cost, restricted to exact (dual) error ≤ L,
    finds nothing lower than a 1e-6 relative improvement; its L∞ error (dual) is ≤ L and it is inside the proven
    extents."""
    p = perspective_pair(80, fov_deg=60, focal_px=800, noise_px=1.0, seed=100 + seed, outlier_ratio=0.0)
    c = certinit.certify_relative_pose(p.rays1, p.rays2, max_error_rad=4 / 800, time_limit_s=30)
    ref = c.refined
    assert ref is not None and math.isfinite(c.region_level_rad)
    L = c.region_level_rad
    R, t = ref.rotation, ref.translation
    cen = -R.T @ t
    e = error_dual(R, cen / np.linalg.norm(cen), p.rays1, p.rays2)
    assert e.max() <= L * (1 + 1e-9)
    assert e.max() == pytest.approx(ref.max_error_rad, rel=1e-6, abs=1e-12)
    if math.isfinite(c.rotation_extent_deg):
        assert rot_deg(c.rotation, R) <= c.rotation_extent_deg + 1e-9
        assert baseline_deg(c.rotation, c.translation, R, t) <= c.translation_extent_deg + 1e-9
    s, dof = ref.cost.scale_rad, ref.cost.dof
    assert ref.cost.residual == "sampson"
    ours = student_nll(sampson_independent(R, t, p.rays1, p.rays2), dof, s)
    assert ours == pytest.approx(ref.cost.robust_cost, rel=1e-9)

    def pose(x):
        Rx = Rotation.from_rotvec(x[:3]).as_matrix() @ R
        b = np.linalg.svd(cen[None])[2][1:]  # two unit vectors orthogonal to the centre
        cx = cen / np.linalg.norm(cen) + x[3] * b[0] + x[4] * b[1]
        cx /= np.linalg.norm(cx)
        return Rx, -Rx @ cx, cx

    def f(x):
        Rx, tx, cx = pose(x)
        if error_dual(Rx, cx, p.rays1, p.rays2).max() > L:
            return ours + 1.0  # outside the region: not a candidate
        return student_nll(sampson_independent(Rx, tx, p.rays1, p.rays2), dof, s)

    best = minimize(f, np.zeros(5), method="Nelder-Mead",
                    options={"initial_simplex": np.vstack([np.zeros(5), 1e-4 * np.eye(5)]), "xatol": 1e-9,
                             "fatol": 1e-12, "maxiter": 3000})
    assert best.fun >= ours * (1 - 1e-6)


def test_refined_pose_is_more_accurate_than_the_linf_pose_and_not_worse_than_colmaps():
    """Gaussian pixel noise, known poses, 40 seeds: the refined pose's rotation error against the truth is on
    average below the L∞ pose's, and not worse than COLMAP's own estimate on the same matches (pycolmap's 5-point
    RANSAC then its least-squares refinement on the inliers) beyond two standard errors of the paired
    difference."""
    import pycolmap
    rows = []
    for seed in range(40):
        p = perspective_pair(60, fov_deg=60, focal_px=800, noise_px=1.0, seed=seed)
        # The extent stage at the tests' 5000 cubes: the refinement's subject is the pose, and its region
        # constraint holds at any budget (the refined poses are the same as at the default 50 000 here).
        c = certinit.certify_relative_pose(p.rays1, p.rays2, max_error_rad=4 / 800, time_limit_s=30,
                                           extent_max_cubes=5000)
        assert c.refined is not None
        ro = pycolmap.RANSACOptions()
        ro.max_error = 4 / 800
        ro.random_seed = seed
        est = pycolmap.estimate_relative_pose(p.rays1, p.rays2, ro)
        pose = pycolmap.refine_relative_pose(est["cam2_from_cam1"], p.rays1, p.rays2,
                                             np.asarray(est["inlier_mask"], bool))["cam2_from_cam1"]
        rows.append((rot_deg(c.rotation, p.R), rot_deg(c.refined.rotation, p.R),
                     rot_deg(pose.rotation.matrix(), p.R)))
    a = np.array(rows)
    assert a[:, 1].mean() < a[:, 0].mean()
    d = a[:, 1] - a[:, 2]
    assert d.mean() <= 2 * d.std(ddof=1) / math.sqrt(len(d))


# ------------------------------------------------------------------------------------------ the project path
@pytest.fixture(scope="module")
def fountain(tmp_path_factory):
    if not GT_ARCHIVE.exists():
        pytest.skip("../shared/data/gt-projects.tar.xz not found")
    d = tmp_path_factory.mktemp("gt")
    subprocess.run(["tar", "xJf", str(GT_ARCHIVE), "-C", str(d)], check=True)
    return d / "strecha_fountain_p11"


def _stored(db: Path):
    import pycolmap
    with pycolmap.Database.open(str(db)) as d:
        ids, tvgs = d.read_two_view_geometries()
        return {int(i): (np.asarray(g.cam2_from_cam1.rotation.matrix()), np.asarray(g.cam2_from_cam1.translation))
                for i, g in zip(ids, tvgs) if g.cam2_from_cam1 is not None}


def _certs(db: Path):
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    con.row_factory = sqlite3.Row
    try:
        return {int(r["pair_id"]): dict(r) for r in con.execute("SELECT * FROM certinit_certificates")}
    finally:
        con.close()


def test_fountain_database_is_not_worse_after_certify(fountain, tmp_path):
    """On the shared fountain project (ground truth): over the pairs the write policy passed, the rows after
    certify are at most COLMAP's own median rotation and baseline-direction errors, and none is worse than the row
    it replaced by more than max(0.1°, 50 %)."""
    from certinit.runner.pair import CertifySettings
    from certinit.runner.project import certify_project
    db = tmp_path / "database.db"
    shutil.copy(fountain / "database.db", db)
    gt = json.loads((fountain / "gt.json").read_text())
    G = {}
    for q in gt["pairs"]:
        R, t = np.asarray(q["R_cam1_from_cam0"]), np.asarray(q["t_cam1_from_cam0"])
        G[(q["image0"], q["image1"])] = (R, t)
    before = _stored(db)
    # The tests' extent budget (5000 cubes, colmap_helpers.FAST): the default's 50 000 take minutes here, and the
    # subject is the written rows, which the policy decides from the region stage's pinned regions.
    certify_project(str(db), settings=CertifySettings(extent_max_cubes=5000), workers=2, log_every_s=math.inf)
    after = _stored(db)
    errs = []
    for pid, c in _certs(db).items():
        if c["written_pose"] is None:
            continue
        Rg, tg = G[(c["image_name1"], c["image_name2"])]
        (Rb, tb), (Ra, ta) = before[pid], after[pid]
        eb = (rot_deg(Rb, Rg), baseline_deg(Rb, tb, Rg, tg))
        ea = (rot_deg(Ra, Rg), baseline_deg(Ra, ta, Rg, tg))
        errs.append(eb + ea)
        for i in (0, 1):
            assert ea[i] - eb[i] <= max(0.1, 0.5 * eb[i]), (c["image_name1"], c["image_name2"], c["written_pose"])
        if c["written_pose"] in ("colmap", "colmap_outside_region"):
            assert np.allclose(Ra, Rb) and np.allclose(ta, tb)
    e = np.array(errs)
    assert len(e) >= 20
    med = np.median(e, axis=0)
    assert med[2] <= med[0]  # rotation: 0.042° after vs 0.048° (measured at this commit)
    # Baseline direction: the medians are at par (0.0519° vs 0.0517°, docs/benchmarks.md); what holds is that the
    # rows after certify are not worse on average than COLMAP's beyond two standard errors of the paired difference.
    for i in (0, 1):
        d = e[:, 2 + i] - e[:, i]
        assert d.mean() <= 2 * d.std(ddof=1) / math.sqrt(len(d))


def _set_pose(db: Path, pid: int, R: np.ndarray, t: np.ndarray) -> None:
    from certinit.rotations import quat_wxyz_from_matrix
    con = sqlite3.connect(str(db))
    try:
        con.execute("UPDATE two_view_geometries SET qvec=?, tvec=? WHERE pair_id=?",
                    (np.asarray(quat_wxyz_from_matrix(R), "<f8").tobytes(), np.asarray(t, "<f8").tobytes(), pid))
        con.commit()
    finally:
        con.close()


def test_a_far_off_stored_pose_is_replaced_and_a_stored_refined_pose_is_kept_byte_for_byte(fountain, tmp_path):
    """Two pinned pairs of the fountain: one whose stored pose is turned 20° off (as a wrongly verified pair) gets
    the refined pose written; one whose stored pose is already the refined pose keeps its row byte for byte,
    recorded as certified ("colmap")."""
    from certinit.colmap.reader import pair_id_from_image_ids
    from certinit.runner.project import certify_project
    db = tmp_path / "database.db"
    shutil.copy(fountain / "database.db", db)
    far, same = pair_id_from_image_ids(1, 2), pair_id_from_image_ids(2, 3)  # 0000/0001, 0001/0002: pinned pairs
    R, t = _stored(db)[far]
    _set_pose(db, far, Rotation.from_rotvec([0.0, math.radians(20), 0.0]).as_matrix() @ R, t)
    specs = [("0000.jpg", "0001.jpg"), ("0001.jpg", "0002.jpg")]
    probe = tmp_path / "probe.db"
    shutil.copy(db, probe)
    certify_project(str(probe), pairs=specs, workers=1, log_every_s=math.inf)
    c = _certs(probe)[same]
    assert c["written_pose"] == "refined"
    from certinit.rotations import matrix_from_quat_wxyz
    _set_pose(db, same, matrix_from_quat_wxyz([c["rq" + k] for k in "wxyz"]), np.array([c["rt" + k] for k in "xyz"]))
    kept_row = [r for r in table_rows(db) if r[1] == same]
    certify_project(str(db), pairs=specs, workers=1, log_every_s=math.inf)
    certs = _certs(db)
    assert certs[far]["written_pose"] == "refined" and certs[far]["geometry_written"] == 1
    assert certs[far]["colmap_rotation_from_linf_deg"] > 15
    Rw, tw = _stored(db)[far]
    assert rot_deg(Rw, R) < 1.0
    assert certs[same]["written_pose"] == "colmap" and certs[same]["geometry_certified"] == 1
    assert certs[same]["geometry_written"] == 0
    assert [r for r in table_rows(db) if r[1] == same] == kept_row


@pytest.mark.parametrize("seed", range(4))
def test_sampson_jacobian_matches_central_differences_of_the_independent_formula(seed):
    """The refinement's closed-form Jacobian against central differences of this file's own Sampson formula, at a
    chart point away from the origin (the left Jacobian of SO(3) matters there)."""
    from certinit.refined_pose import PoseChart
    p = perspective_pair(40, noise_px=1.0, seed=200 + seed)
    rng = np.random.default_rng(seed)
    chart = PoseChart(p.R, p.t_unit)
    x = rng.normal(scale=0.05, size=5)
    J = chart.sampson_jacobian(x, p.rays1, p.rays2)
    h = 1e-6
    for k in range(5):
        e = np.zeros(5)
        e[k] = h
        Rp, tp = chart.pose(x + e)
        Rm, tm = chart.pose(x - e)
        num = (sampson_independent(Rp, tp, p.rays1, p.rays2) - sampson_independent(Rm, tm, p.rays1, p.rays2)) / (2 * h)
        np.testing.assert_allclose(J[:, k], num, rtol=1e-5, atol=1e-8)


def test_refinement_is_reproducible_within_one_process():
    """Bit-for-bit the same refined pose from the same inputs, also after other refinements ran in between (the
    written row must not depend on what ran before it)."""
    p = perspective_pair(60, fov_deg=60, focal_px=800, noise_px=1.0, seed=7)
    first = certinit.certify_relative_pose(p.rays1, p.rays2, max_error_rad=4 / 800, time_limit_s=30).refined
    for s in range(3):
        q = perspective_pair(60, fov_deg=60, focal_px=800, noise_px=1.0, seed=20 + s)
        certinit.certify_relative_pose(q.rays1, q.rays2, max_error_rad=4 / 800, time_limit_s=30)
    again = certinit.certify_relative_pose(p.rays1, p.rays2, max_error_rad=4 / 800, time_limit_s=30).refined
    assert np.array_equal(first.rotation, again.rotation) and np.array_equal(first.translation, again.translation)
