"""COLMAP reading, bearings, pair selection and pre-flight errors (fast, no engine calls)."""

from __future__ import annotations

import sqlite3
import subprocess
import sys

import numpy as np
import pycolmap
import pytest

from certinit.colmap.reader import (BearingCache, DatabaseError, DatabaseLockedError, PairSelectionError,
                                    check_database, dedupe_matches, image_ids_from_pair_id, keypoint_bearings,
                                    pair_correspondences, pair_id_from_image_ids, read_project)
from certinit.colmap.pairs import select_pairs

from colmap_helpers import file_bytes, get_inliers, get_keypoints, set_inliers, set_keypoints, tiny_project

pycolmap.logging.minloglevel = 2


@pytest.fixture(scope="module")
def proj_db(tmp_path_factory):
    return tiny_project(tmp_path_factory.mktemp("io"))


def test_pair_id_matches_pycolmap():
    for a, b in [(1, 2), (3, 2), (7, 100), (2147483646, 5)]:
        assert pair_id_from_image_ids(a, b) == pycolmap.image_pair_to_pair_id(a, b)
        assert image_ids_from_pair_id(pair_id_from_image_ids(a, b)) == pycolmap.pair_id_to_image_pair(
            pycolmap.image_pair_to_pair_id(a, b))


def test_bearings_fisheye_beyond_90_nan_outside():
    fe = pycolmap.Camera(model="OPENCV_FISHEYE", width=1024, height=768,
                         params=[300, 300, 512, 384, 0.01, 0, 0, 0], camera_id=1)
    th = np.deg2rad([10, 45, 80, 95])
    q = np.c_[512 + 300 * th * (1 + 0.01 * th ** 2), np.full(4, 384.0)]
    q = np.vstack([q, [np.nan, 3.0], [-1.0, 5.0], [2000.0, 3.0]])
    b = keypoint_bearings(fe, q)
    assert b.valid.tolist() == [True, True, True, False, False, False, False]
    assert b.reasons == {"fisheye_beyond_90deg": 1, "non_finite_keypoint": 1, "outside_image": 2}
    assert np.allclose(np.linalg.norm(b.rays[b.valid], axis=1), 1.0)
    assert np.isnan(b.rays[~b.valid]).all()
    # valid rays agree with the model
    assert np.allclose(fe.img_from_cam(b.rays[b.valid]), q[:3], atol=1e-6)


def test_bearings_unprojection_failure_dropped():
    cam = pycolmap.Camera(model="SIMPLE_RADIAL", width=1024, height=768, params=[500, 512, 384, -0.3], camera_id=1)
    b = keypoint_bearings(cam, np.array([[0.0, 0.0], [512.0, 384.0], [1024.0, 768.0]]))
    assert b.valid.tolist() == [False, True, False]
    assert sum(b.reasons.values()) == 2


def test_dedupe():
    kept, exact, conflict = dedupe_matches(np.array([[0, 1], [0, 1], [2, 3], [2, 4], [5, 3], [6, 7]]))
    assert kept.tolist() == [[0, 1], [2, 3], [6, 7]] and exact == 1 and conflict == 2


def test_read_project_and_bearings(proj_db):
    p = read_project(proj_db)
    assert len(p.images) == 4 and len(p.geometries) == 6
    models = {c.model_name for c in p.cameras.values()}
    assert "OPENCV" in models and "SIMPLE_RADIAL" in models
    cache = BearingCache(p)
    for pid, rec in p.geometries.items():
        assert rec.image_id1 < rec.image_id2
        pc = pair_correspondences(p, pid, cache)
        assert pc.error is None
        assert pc.num_used + pc.num_dropped == pc.num_input
        # bearings project back onto the keypoints of the right image (stored order)
        for side, iid, rays in ((0, pc.image_id1, pc.rays1), (1, pc.image_id2, pc.rays2)):
            xy = p.keypoints[iid][pc.matches[:, side]]
            assert np.allclose(p.camera_of(iid).img_from_cam(rays), xy, atol=1e-4)


def test_raw_matches_on_request(proj_db):
    p = read_project(proj_db, raw_matches=True)
    assert p.raw_matches and all(m.shape[1] == 2 for m in p.raw_matches.values())
    pid = sorted(p.geometries)[0]
    pc = pair_correspondences(p, pid, BearingCache(p), source="matches")
    assert pc.num_input == p.raw_matches[pid].shape[0] >= p.geometries[pid].num_inliers


def test_nan_keypoints_and_duplicates_dropped_and_counted(proj_db, tmp_path):
    db = tmp_path / "d.db"
    db.write_bytes(file_bytes(proj_db))
    p0 = read_project(db)
    pid = sorted(p0.geometries)[0]
    i1, i2 = image_ids_from_pair_id(pid)
    m = get_inliers(db, pid)
    kp = get_keypoints(db, i1)
    kp[m[:3, 0], 0] = np.nan
    set_keypoints(db, i1, kp)
    set_inliers(db, pid, np.vstack([m, m[5:7], [[m[8, 0], m[9, 1]]]]))  # 2 exact + 1 keypoint reuse
    p = read_project(db)
    pc = pair_correspondences(p, pid, BearingCache(p))
    assert pc.dropped.get("non_finite_keypoint") == 3
    assert pc.dropped.get("duplicate", 0) >= 2 and pc.dropped.get("duplicate_keypoint", 0) >= 1
    assert np.isfinite(pc.rays1).all() and pc.num_used + pc.num_dropped == pc.num_input


def test_matches_past_keypoints_is_a_pair_error(proj_db, tmp_path):
    db = tmp_path / "m.db"
    db.write_bytes(file_bytes(proj_db))
    p0 = read_project(db)
    pid = sorted(p0.geometries)[1]
    i1, i2 = image_ids_from_pair_id(pid)
    m = get_inliers(db, pid)
    m[0, 1] = p0.keypoints[i2].shape[0] + 10
    set_inliers(db, pid, m)
    p = read_project(db)
    pc = pair_correspondences(p, pid, BearingCache(p))
    assert pc.error is not None and "index past the keypoint arrays" in pc.error and "\n" not in pc.error
    # the other pairs are unaffected
    other = [q for q in p.geometries if q != pid][0]
    assert pair_correspondences(p, other, BearingCache(p)).error is None


def test_pair_selection(proj_db, tmp_path):
    p = read_project(proj_db)
    allp = select_pairs(p)
    assert allp.pair_ids == sorted(p.geometries)
    assert select_pairs(p, min_inliers=10 ** 6).pair_ids == []
    names = {i: img.name for i, img in p.images.items()}
    pid = sorted(p.geometries)[2]
    i1, i2 = image_ids_from_pair_id(pid)
    assert select_pairs(p, pairs=[(names[i2], names[i1])]).pair_ids == [pid]   # any order -> stored order
    assert select_pairs(p, pairs=[(str(i1), str(i2))]).pair_ids == [pid]       # ids
    f = tmp_path / "pairs.txt"
    f.write_text(f"# comment\n{names[i1]} {names[i2]}\n\n{names[i2]} {names[i1]} extra\n")
    assert select_pairs(p, pairs_file=str(f)).pair_ids == [pid]
    f.write_text(f"{names[i1]} {names[i2]}\n{names[i1]} nope.png\n")
    with pytest.raises(PairSelectionError) as e:
        select_pairs(p, pairs_file=str(f))
    msg = str(e.value)
    assert f"{f}:2" in msg and "nope.png" in msg and "\n" not in msg
    with pytest.raises(PairSelectionError):
        select_pairs(p, pairs=[("999", names[i1])])


def test_preflight_errors(tmp_path, proj_db):
    with pytest.raises(DatabaseError, match="no such file"):
        check_database(str(tmp_path / "missing.db"))
    assert not (tmp_path / "missing.db").exists()
    txt = tmp_path / "text.db"
    txt.write_text("hello, not a database\n")
    with pytest.raises(DatabaseError, match="not an SQLite database"):
        check_database(str(txt))
    other = tmp_path / "other.db"
    con = sqlite3.connect(other)
    con.execute("CREATE TABLE foo (x)")
    con.commit()
    con.close()
    before = file_bytes(other)
    with pytest.raises(DatabaseError, match="not a COLMAP database"):
        check_database(str(other))
    with pytest.raises(DatabaseError):
        check_database(str(tmp_path))  # a directory
    assert file_bytes(other) == before
    check_database(str(proj_db))  # fine


def test_locked_database(proj_db, tmp_path):
    db = tmp_path / "l.db"
    db.write_bytes(file_bytes(proj_db))
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sqlite3, sys, time; c = sqlite3.connect(sys.argv[1], isolation_level=None); "
        "c.execute('BEGIN EXCLUSIVE'); print('locked', flush=True); time.sleep(30)"), str(db)],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(DatabaseLockedError, match="locked"):
            check_database(str(db))
    finally:
        holder.kill()
        holder.wait()
