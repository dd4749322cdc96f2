"""The outlier search (``certify_relative_pose(..., max_outliers=K)``, docs/method.md §10) against independent
computations.

Facts used (errors from tests/oracles.py's closed-form dual, never the engine's):
* the injected outliers are known, and every true inlier fits the true pose within τ/2 (checked first), so the
  largest consistent set has at least as many correspondences as there are inliers;
* every pose's count of correspondences within τ is a lower bound on the maximum count: a dense sample of rotations
  and centres (oracle errors) may never exceed the proven bound ``max_inliers_bound``;
* small N: the maximum count is decided by brute force over subsets. A subset is feasible at τ when a pose fits it
  within τ (the pose found, its errors recomputed by the oracle), infeasible when the engine's *normal* consistency
  decision proves no pose fits it (status INCONSISTENT: the zeroth-order cube test of docs/method.md §3–§4,
  itself checked against oracles in test_engine_oracles.py; none of the outlier search's code, no K-outlier test);
* the returned pose fits the kept set within τ and violates each removed correspondence (oracle errors).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import oracles as O
from certinit.synthetic import perspective_pair

certinit = pytest.importorskip("certinit")
pytest.importorskip("certinit._core")

TAU = 4.0 / 800.0  # 4 px at f = 800 px, radians
REL = 1e-9  # the exact error's own relative precision (docs/method.md §2.3), for comparisons with the oracle


def _pair(n, ratio, seed, fov=60.0, noise_px=0.4):
    p = perspective_pair(n, fov_deg=fov, focal_px=800.0, noise_px=noise_px, outlier_ratio=ratio, seed=seed)
    R, c = p.R, p.c / np.linalg.norm(p.c)
    e = O.error_dual(R, c, p.rays1, p.rays2)
    assert np.all(e[p.inliers] < TAU / 2), "precondition: every true inlier within τ/2 of the true pose"
    return p


def _oracle_errors(o, rays1, rays2):
    R, c = O.pose_to_rc(o.rotation, o.translation)
    return O.error_dual(R, c, rays1, rays2)


def _check_pose(o, rays1, rays2):
    e = _oracle_errors(o, rays1, rays2)
    assert np.all(e[o.kept] <= TAU * (1 + REL)), "a kept correspondence above τ"
    assert np.all(e[o.removed] >= TAU * (1 - REL)), "a removed correspondence the pose fits"
    assert o.kept_count + o.outlier_count == rays1.shape[0]


@pytest.mark.parametrize("n, ratio, seed, fov", [(80, 0.05, 1, 60.0), (80, 0.1, 2, 45.0), (40, 0.2, 3, 70.0)])
def test_the_kept_set_holds_every_true_inlier_and_its_count_is_proven(n, ratio, seed, fov):
    p = _pair(n, ratio, seed, fov)
    cert = certinit.certify_relative_pose(p.rays1, p.rays2, max_error_rad=TAU, max_outliers=n // 2, time_limit_s=30,
                                          bound_extents=False)
    o = cert.outliers
    assert o is not None and o.status is certinit.CertificateStatus.OPTIMAL, o
    assert o.complete and o.max_inliers_bound == o.kept_count
    assert set(np.flatnonzero(p.inliers)) <= set(o.kept.tolist())
    _check_pose(o, p.rays1, p.rays2)
    # the certificate is the kept set's: its UB (the exact L∞ error of its pose on the kept rays) is within τ
    assert cert.num_correspondences == o.kept_count and cert.upper_bound_rad <= TAU
    R, c = O.pose_to_rc(cert.rotation, cert.translation)
    assert O.cost_dual(R, c, p.rays1[o.kept], p.rays2[o.kept]) == pytest.approx(cert.upper_bound_rad, rel=1e-7)
    assert cert.lower_bound_rad <= cert.upper_bound_rad


def _feasible(rays1, rays2):
    """Does some pose fit every correspondence within τ? True with an oracle-checked pose, False when the normal
    consistency decision proves none does; anything else fails the test (undecided)."""
    c = certinit.certify_relative_pose(rays1, rays2, max_error_rad=TAU, region_factor=0, bound_extents=False,
                                       gap_tol=0.5, time_limit_s=20, refine=False)
    if c.status is certinit.CertificateStatus.INCONSISTENT:
        return False
    R, cc = O.pose_to_rc(c.rotation, c.translation)
    cost = O.cost_dual(R, cc, rays1, rays2)
    if cost <= TAU * (1 + REL):
        return True
    raise AssertionError(f"subset undecided: {c}")


@pytest.mark.parametrize("seed, ratio", [(4, 0.2), (5, 0.2), (8, 0.3)])
def test_brute_force_over_subsets_agrees_on_the_maximum_count(seed, ratio):
    n = 10
    p = _pair(n, ratio, seed, fov=60.0)
    cert = certinit.certify_relative_pose(p.rays1, p.rays2, max_error_rad=TAU, max_outliers=2, time_limit_s=20,
                                          bound_extents=False)
    o = cert.outliers
    _check_pose(o, p.rays1, p.rays2)
    # the largest feasible subset size, from N down (a feasible size ends it; every larger size is infeasible)
    brute = None
    for size in range(n, n - 4, -1):
        if any(_feasible(p.rays1[list(s)], p.rays2[list(s)]) for s in itertools.combinations(range(n), size)):
            brute = size
            break
    assert brute is not None
    if brute >= n - 2:
        assert o.status is certinit.CertificateStatus.OPTIMAL and o.kept_count == o.max_inliers_bound == brute
    else:
        # more than K = 2 outliers: proven that no pose fits all but 2
        assert o.status is certinit.CertificateStatus.INCONSISTENT and o.max_inliers_bound < n - 2
        assert o.kept_count <= brute <= o.max_inliers_bound


def _dense_max_count(rays1, rays2, rotvecs, n_dirs):
    k = np.arange(n_dirs) + 0.5
    th = np.arccos(1 - 2 * k / n_dirs)
    ph = np.pi * (1 + 5 ** 0.5) * k
    dirs = np.c_[np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)]
    best = 0
    for rv in rotvecs:
        e = O.errors_dual_batch(O.rotmat(rv), dirs, rays1, rays2)
        best = max(best, int(np.max(np.sum(e <= TAU, axis=1))))
    return best


def test_no_sampled_pose_fits_more_than_the_proven_bound():
    """Rotations near the returned one and the truth (where counts are high) and over the whole ball, each with a
    Fibonacci sphere of centres, oracle errors: no sample beats the bound; one near the pose reaches the count."""
    from scipy.spatial.transform import Rotation

    p = _pair(30, 0.2, 6, fov=50.0)
    cert = certinit.certify_relative_pose(p.rays1, p.rays2, max_error_rad=TAU, max_outliers=15, time_limit_s=20,
                                          bound_extents=False)
    o = cert.outliers
    rng = np.random.default_rng(0)
    near = []
    for R0 in (o.rotation, p.R):
        r0 = Rotation.from_matrix(R0)
        for _ in range(80):
            d = rng.normal(size=3)
            d *= rng.uniform(0, 0.02) / np.linalg.norm(d)
            near.append((Rotation.from_rotvec(d) * r0).as_rotvec())
    far = [Rotation.random(random_state=int(s)).as_rotvec() for s in rng.integers(0, 2**31, 100)]
    assert _dense_max_count(p.rays1, p.rays2, near + far, 1500) <= o.max_inliers_bound
    # the sampler is not blind: with the returned pose's own centre among the samples it finds the kept count
    R, c = O.pose_to_rc(o.rotation, o.translation)
    assert int(np.sum(O.errors_dual_batch(R, c[None], p.rays1, p.rays2) <= TAU * (1 + REL))) == o.kept_count


def test_a_cap_below_the_outliers_is_inconsistent_and_the_cap_needs_tau():
    p = _pair(30, 0.2, 7)
    cert = certinit.certify_relative_pose(p.rays1, p.rays2, max_error_rad=TAU, max_outliers=2, time_limit_s=20,
                                          bound_extents=False)
    o = cert.outliers
    assert o.status is certinit.CertificateStatus.INCONSISTENT and o.max_inliers_bound < 28
    _check_pose(o, p.rays1, p.rays2)
    with pytest.raises(certinit.InputError, match="max_outliers"):
        certinit.certify_relative_pose(p.rays1, p.rays2, max_outliers=2)


def test_certify_max_outliers_names_the_matches_that_break_a_real_pair(tmp_path):
    """kermit003/kermit010 (45 COLMAP inliers, INCONSISTENT at 4 px): `certify --max-outliers` stores the kept count,
    the bound, the removed matches and the pose; the pose fits exactly `kept` of the pair's matches within τ and
    misses the removed ones (oracle errors on the pair's own bearings); nothing is written back; report names them."""
    import json
    import math
    import subprocess
    from pathlib import Path

    from colmap_helpers import cli, copy_db, file_bytes
    from certinit.colmap.writer import read_certificates

    shared = Path(__file__).resolve().parents[2] / "shared" / "data" / "real-projects.tar.xz"
    if not shared.exists():
        pytest.skip(f"{shared} not found (the shared data lives beside the repository)")
    subprocess.run(["tar", "xJf", str(shared), "-C", str(tmp_path), "kermit/database.db"], check=True)
    db = copy_db(tmp_path / "kermit" / "database.db", tmp_path / "database.db")
    before = file_bytes(db)
    pair = ("kermit003.jpg", "kermit010.jpg")
    r = cli("certify", db, "-q", "--no-progress", "--pair", *pair, "--max-outliers", "5", "--no-extents")
    assert r.returncode == 0, r.stderr
    (row,) = read_certificates(str(db))
    assert row["status"] == "INCONSISTENT" and row["geometry_written"] == 0
    assert row["outlier_status"] == "OPTIMAL" and row["kept"] == row["max_inliers_bound"] < row["num_used"]
    removed = json.loads(row["removed_json"])
    assert len(removed) == row["outliers"] == row["num_used"] - row["kept"]
    b = certinit.pair_bearings(str(db), *pair)
    R = _rotation_from_wxyz([row["oqw"], row["oqx"], row["oqy"], row["oqz"]])
    t = np.array([row["otx"], row["oty"], row["otz"]])
    tau = math.atan2(4.0, row["focal_px"])
    e = O.error_dual(*O.pose_to_rc(R, t), b.rays1, b.rays2)
    assert int(np.sum(e <= tau * (1 + REL))) == row["kept"]
    bad = {tuple(m["match"]) for m in removed}
    for i, m in enumerate(b.matches):
        assert (tuple(int(k) for k in m) in bad) == bool(e[i] > tau * (1 - REL))
    assert row["kept_upper_bound_px"] <= 4.0 + 1e-9
    rep = cli("report", db)
    assert rep.returncode == 0 and "outlier sets" in rep.stdout
    m0 = removed[0]["match"]
    assert f"{m0[0]}→{m0[1]}" in rep.stdout
    assert cli("restore", db).returncode == 0 and file_bytes(db) == before


def _rotation_from_wxyz(q):
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()


def test_repair_writes_the_kept_matches_and_restore_is_byte_identical(tmp_path):
    """sacre_coeur 17295357/44120379 (136 inliers, INCONSISTENT at 4 px, one bad match): `certify --max-outliers
    --repair` writes the pair with its 135 kept matches (the kept set proven maximal, its certificate OPTIMAL and pinned
    down); `restore` gives the file back byte for byte; `--repair` alone is a usage error."""
    import subprocess
    from pathlib import Path

    from colmap_helpers import cli, copy_db, file_bytes, table_rows
    from certinit.colmap.writer import read_certificates

    shared = Path(__file__).resolve().parents[2] / "shared" / "data" / "real-projects.tar.xz"
    if not shared.exists():
        pytest.skip(f"{shared} not found (the shared data lives beside the repository)")
    subprocess.run(["tar", "xJf", str(shared), "-C", str(tmp_path), "sacre_coeur/database.db"], check=True)
    db = copy_db(tmp_path / "sacre_coeur" / "database.db", tmp_path / "database.db")
    before, rows_before = file_bytes(db), {r[1]: r for r in table_rows(db)}
    assert cli("certify", db, "--repair", "--no-progress").returncode == 2
    pair = ("17295357_9106075285.jpg", "44120379_8371960244.jpg")
    r = cli("certify", db, "-q", "--no-progress", "--pair", *pair, "--max-outliers", "30", "--repair", "--no-extents")
    assert r.returncode == 0, r.stderr
    (row,) = read_certificates(str(db))
    assert row["status"] == "INCONSISTENT" and row["outlier_status"] == "OPTIMAL" and row["kept_status"] == "OPTIMAL"
    assert row["written_pose"] == "repaired" and row["geometry_written"] == 1 and row["geometry_certified"] == 1
    written = {r[1]: r for r in table_rows(db)}[row["pair_id"]]
    assert written != rows_before[row["pair_id"]]
    assert cli("restore", db).returncode == 0 and file_bytes(db) == before
