"""The shared real COLMAP projects (real photographs, ../shared/data) through the command line's defaults, and
the default write policy: only pinned-down optimal poses are written; every other pair keeps its COLMAP row.

The projects are unpacked into a temporary directory; the shared files are never written."""

from __future__ import annotations

import math
import sqlite3
import subprocess
from pathlib import Path

import numpy as np
import pytest

import oracles as O
from certinit.colmap.reader import BearingCache, pair_correspondences, read_project
from certinit.colmap.writer import read_certificates
from certinit.runner.pair import CertifySettings
from certinit.runner.project import certify_project
from scipy.spatial.transform import Rotation

from colmap_helpers import FAST, cli, copy_db, table_rows, tiny_project

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "real-projects.tar.xz"
FINAL = {"OPTIMAL", "AMBIGUOUS", "INCONSISTENT", "SKIPPED"}


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    if not SHARED.exists():
        pytest.skip(f"{SHARED} not found (the shared data lives beside the repository)")
    d = tmp_path_factory.mktemp("real")
    subprocess.run(["tar", "xJf", str(SHARED), "-C", str(d)], check=True)
    return d


@pytest.mark.parametrize("name", ["kermit", "bundler_et", "sacre_coeur"])
def test_real_project_ends_with_final_statuses_and_writes_only_pinned_poses(real, tmp_path, name):
    src = real / name / "database.db"
    db = copy_db(src, tmp_path / "database.db")
    before = table_rows(db)
    # sacre_coeur's full certificates take minutes (pairs at the 60 s limit on 2 cores, docs/benchmarks.md): its
    # decisions are checked on the fast path, the full certificates of the other projects on the default one (the
    # extent stage capped at 5000 cubes: its extents are not what this test checks)
    fast = ["--decide-only"] if name == "sacre_coeur" else ["--extent-max-cubes", "5000"]
    r = cli("certify", db, "-q", "--no-progress", *fast)
    assert r.returncode == 0, r.stderr  # 0: every pair got a final status
    rows = read_certificates(str(db))
    assert len(rows) == len(read_project(str(src)).geometries)
    assert {row["status"] for row in rows} <= FINAL, {row["status"] for row in rows}
    after = {row[1]: row for row in table_rows(db)}
    orig = {row[1]: row for row in before}
    proj = read_project(str(src))
    cache = BearingCache(proj)
    for row in rows:
        pid = row["pair_id"]
        if row["geometry_written"]:
            assert row["status"] == "OPTIMAL" and row["region_pinned"] == 1 and row["ambiguous"] == 0
            assert row["upper_bound_px"] <= 4.0 and row["rotation_extent_deg"] <= 2.0
            assert row["translation_extent_deg"] <= 10.0 and row["reason"] is None
        else:
            assert after[pid] == orig[pid], f"pair {pid} ({row['status']}) changed although not written"
            assert row["reason"]
        if row["status"] == "INCONSISTENT":
            assert row["lower_bound_px"] >= 4.0 * (1 - 1e-9)
        if row["status"] == "AMBIGUOUS":
            # the witness fits within L by the independent closed-form error, and lies beyond a threshold
            pc = pair_correspondences(proj, pid, cache)
            Rw = Rotation.from_quat([row["wqx"], row["wqy"], row["wqz"], row["wqw"]]).as_matrix()
            cw = -Rw.T @ np.array([row["wtx"], row["wty"], row["wtz"]])
            assert O.cost_dual(Rw, cw, pc.rays1, pc.rays2) <= row["region_level_rad"] * (1 + 1e-9)
            R = Rotation.from_quat([row["qx"], row["qy"], row["qz"], row["qw"]]).as_matrix()
            c = -R.T @ np.array([row["tx"], row["ty"], row["tz"]])
            rot = math.degrees(Rotation.from_matrix(R.T @ Rw).magnitude())
            tra = math.degrees(float(O.angle(O.unit(c), O.unit(cw))))
            assert rot > 2.0 or tra > 10.0
    r = cli("restore", db, "-q")
    assert r.returncode == 0, r.stderr
    assert table_rows(db) == before


def test_a_start_just_above_tau_tries_the_other_candidates_basins(real):
    """sacre_coeur pair 4294967300 (338 inliers): its best-scored candidate refines to 4.45 px, above τ = 4 px, but the
    RANSAC candidate's basin, 41° away, holds a pose of ~3 px. Started there, the pair needs no consistency search:
    AMBIGUOUS within the first cubes (157 829 before). Its upper bound is the independent closed-form error of the
    returned pose, and below τ."""
    from certinit.runner.pair import certify_correspondences, pair_focal_px

    proj = read_project(str(real / "sacre_coeur" / "database.db"))
    pc = pair_correspondences(proj, 4294967300, BearingCache(proj))
    focal = pair_focal_px(proj, pc.image_id1, pc.image_id2)
    # the decision (the fast path): the start's basin is what is tested, not the gap
    cert = certify_correspondences(pc, CertifySettings(stop_if_ambiguous=True, bound_extents=False), focal_px=focal,
                                   threads=1)
    assert cert.status.name == "AMBIGUOUS"
    assert cert.stats.cubes_tested <= 1000
    tau = math.atan2(4.0, focal)
    R = cert.rotation
    c = -R.T @ np.asarray(cert.translation)
    independent = O.cost_dual(R, c, pc.rays1, pc.rays2)
    assert independent == pytest.approx(cert.upper_bound_rad, rel=1e-6)
    assert cert.upper_bound_rad <= tau
    assert cert.stats.initial_upper_bound_rad <= tau


def test_default_policy_writes_only_pinned_pairs_and_unwrites_earlier_geometries(tmp_path):
    db = tiny_project(tmp_path / "p")
    original = table_rows(db)
    by_pid = {row[1]: row for row in original}
    # --write all first: every pair gets a geometry.
    res_all = certify_project(str(db), settings=CertifySettings(**FAST))
    assert res_all.geometries_written == len(res_all.results)
    # Then the default policy: pairs that are not pinned down get their COLMAP row back, byte for byte.
    res = certify_project(str(db), settings=CertifySettings(gap_tol=FAST["gap_tol"]), overwrite=True)
    rows = {r["pair_id"]: r for r in read_certificates(str(db))}
    now = {row[1]: row for row in table_rows(db)}
    written = [pid for pid, r in rows.items() if r["geometry_written"]]
    assert res.geometries_written == len(written)
    for pid, r in rows.items():
        decision, reason = next(x for x in res.results if x.pair_id == pid).geometry_decision(res.settings)
        # a pair the policy passes gets a row (or keeps COLMAP's where it fits better: docs/database.md, "The
        # written pose"); COLMAP's rows of this project hold no pose, so every passed pair is written here
        assert bool(r["geometry_written"]) == decision
        assert (r["written_pose"] is not None) == decision
        if not decision:
            assert now[pid] == by_pid[pid] and r["reason"] == reason and reason
    con = sqlite3.connect(db)
    backed_up = {row[0] for row in con.execute("SELECT pair_id FROM certinit_backup")}
    con.close()
    assert backed_up == set(written)
    r = cli("restore", db, "-q")
    assert r.returncode == 0, r.stderr
    assert table_rows(db) == original
