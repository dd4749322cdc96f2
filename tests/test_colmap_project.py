"""End to end: certify a COLMAP project, write back, restore, resume, map, CLI errors."""

from __future__ import annotations

import json
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pycolmap
import pytest

from certinit.colmap.reader import image_ids_from_pair_id, read_project
from certinit.colmap.writer import read_certificates, restore
from certinit.runner.pair import CertifySettings
from certinit.runner.project import certify_project

from colmap_helpers import (FAST, cli, copy_db, db_content, file_bytes, get_inliers, get_keypoints, popen_cli,
                            set_inliers, set_keypoints, table_rows, tables, tiny_project)

pycolmap.logging.minloglevel = 2
CLI_FAST = ["--gap", str(FAST["gap_tol"]), "--time-limit", str(FAST["time_limit_s"]), "--write", FAST["write"], "-q",
            "--no-progress", "--extent-max-cubes", str(FAST["extent_max_cubes"])]


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    return tiny_project(tmp_path_factory.mktemp("orig"))


@pytest.fixture(scope="module")
def certified(original, tmp_path_factory):
    """(db path, ProjectResult) of one uninterrupted library run."""
    db = copy_db(original, tmp_path_factory.mktemp("cert") / "database.db")
    res = certify_project(str(db), settings=CertifySettings(**FAST))
    return db, res


def test_every_verified_pair_gets_a_certificate(original, certified):
    db, res = certified
    proj = read_project(original)
    rows = {r["pair_id"]: r for r in read_certificates(str(db))}
    assert set(rows) == set(proj.geometries)
    for pid, r in rows.items():
        # A final status for every pair; on these 60-point pairs a witness 2° away can make one AMBIGUOUS.
        assert r["status"] in ("OPTIMAL", "AMBIGUOUS"), r
        assert sum(row["status"] == "OPTIMAL" for row in rows.values()) >= len(rows) - 2
        i1, i2 = image_ids_from_pair_id(pid)
        assert (r["image_id1"], r["image_id2"]) == (i1, i2)
        assert r["image_name1"] == proj.images[i1].name and r["image_name2"] == proj.images[i2].name
        assert r["lower_bound_rad"] <= r["upper_bound_rad"] + 1e-15
        if r["status"] == "OPTIMAL":
            assert r["gap_rad"] <= max(FAST["gap_tol"] * r["upper_bound_rad"], 1e-6) * (1 + 1e-9)
            assert r["rotation_extent_deg"] <= 2.0 and r["translation_extent_deg"] <= 10.0 and r["region_pinned"]
        else:
            assert r["ambiguous"] == 1 and r["wqw"] is not None and r["witness_cost_rad"] <= r["region_level_rad"]
        assert r["upper_bound_px"] == pytest.approx(np.tan(r["upper_bound_rad"]) * r["focal_px"])
        assert r["num_used"] + r["num_dropped"] == r["num_input"]
        assert r["geometry_written"] == 1 and r["cubes"] > 0 and r["seconds"] > 0
        s = json.loads(r["settings"])
        assert s["gap_tol"] == FAST["gap_tol"] and r["certinit_version"]
    assert res.geometries_written == len(rows)


def test_stored_pose_equals_certificate_both_orders(certified):
    db, res = certified
    by_pid = {r.pair_id: r for r in res.results}
    rows = {r["pair_id"]: r for r in read_certificates(str(db))}
    with pycolmap.Database.open(str(db)) as d:
        for pid, r in by_pid.items():
            i1, i2 = image_ids_from_pair_id(pid)
            g = d.read_two_view_geometry(i1, i2)
            assert g.config == int(pycolmap.TwoViewGeometryConfiguration.CALIBRATED)
            T = g.cam2_from_cam1
            q = rows[pid]
            # the row holds the written pose (docs/database.md, "The written pose"): the refined one here (the tiny
            # project's rows have no stored pose to compare with), its quaternion in the rq* columns
            assert q["written_pose"] == "refined" and q["geometry_certified"] == 1
            written = r.refined
            assert written is not None
            assert np.allclose(T.rotation.matrix(), written.rotation, atol=1e-12)
            assert np.allclose(T.translation, written.translation, atol=1e-12)
            assert abs(np.linalg.norm(T.translation) - 1) < 1e-12
            assert np.allclose(T.rotation.quat, [q["rqx"], q["rqy"], q["rqz"], q["rqw"]], atol=1e-12) or \
                np.allclose(T.rotation.quat, -np.array([q["rqx"], q["rqy"], q["rqz"], q["rqw"]]), atol=1e-12)
            # E = [t]x R, as pycolmap computes it
            assert np.allclose(g.E, pycolmap.essential_matrix_from_pose(T), atol=1e-12)
            assert np.array_equal(g.inlier_matches, r.matches)
            # reversed order: inverted pose, swapped columns
            gr = d.read_two_view_geometry(i2, i1)
            assert np.allclose(gr.cam2_from_cam1.matrix(), T.inverse().matrix(), atol=1e-12)
            assert np.array_equal(gr.inlier_matches, r.matches[:, ::-1])
            # the L∞ pose really is the certified optimum (max angular error of the pair = UB), and the written one
            # lies in the certified region (error ≤ L), both recomputed by the closed-form dual of the oracles
            from oracles import error_dual
            pc_rays = _rays(d, i1, i2, r.matches)
            err = error_dual(r.rotation, -r.rotation.T @ r.translation, *pc_rays)
            assert err.max() == pytest.approx(r.upper_bound_rad, rel=1e-9, abs=1e-12)
            Tw = np.asarray(T.rotation.matrix())
            ew = error_dual(Tw, -Tw.T @ np.asarray(T.translation), *pc_rays)
            assert ew.max() <= r.region_level_rad * (1 + 1e-12)
            assert ew.max() == pytest.approx(q["written_max_error_rad"], rel=1e-9, abs=1e-12)


def _rays(d, i1, i2, m):
    out = []
    for iid, col in ((i1, 0), (i2, 1)):
        img = d.read_image(iid)
        cam = d.read_camera(img.camera_id)
        kp = d.read_keypoints(iid)[:, :2].astype(np.float64)
        out.append(np.ascontiguousarray(cam.cam_ray_from_img(kp[m[:, col]])))
    return out


def test_fundamental_only_for_pinhole_like(certified):
    db, res = certified
    with pycolmap.Database.open(str(db)) as d:
        cams = {c.camera_id: c for c in d.read_all_cameras()}
        for r in res.results:
            g = d.read_two_view_geometry(r.image_id1, r.image_id2)
            c1, c2 = cams[d.read_image(r.image_id1).camera_id], cams[d.read_image(r.image_id2).camera_id]
            pinhole = {c1.model_name, c2.model_name} <= {"PINHOLE", "SIMPLE_PINHOLE"}
            assert (g.F is not None) == pinhole


def test_restore_is_byte_identical(original, certified, tmp_path):
    db = copy_db(certified[0], tmp_path / "r.db")
    assert table_rows(db) != table_rows(original)
    res = restore(str(db))
    assert res.rows == len(certified[1].results) and not res.audit_kept
    # a copy without its byte copy (<database>.certinit-before): the rows come back, restore does not claim the bytes
    assert not res.bytes_restored and res.byte_copy is None
    assert res.tables_dropped == ("certinit_backup", "certinit_certificates")
    assert table_rows(db) == table_rows(original)
    assert tables(db) == tables(original)
    r = cli("restore", db)  # idempotent
    assert r.returncode == 0 and table_rows(db) == table_rows(original)


def test_resume_retries_failed_pairs(certified, tmp_path):
    db = copy_db(certified[0], tmp_path / "failed.db")
    pid = certified[1].results[0].pair_id
    con = sqlite3.connect(str(db))  # no pycolmap connection is open on this file
    with con:
        con.execute("UPDATE certinit_certificates SET status = 'FAILED', reason = 'killed' WHERE pair_id = ?", (pid,))
    con.close()
    res = certify_project(str(db), settings=CertifySettings(**FAST))
    assert [r.pair_id for r in res.results] == [pid]
    assert len(res.already_done) == len(certified[1].results) - 1
    assert res.results[0].status != "FAILED"


def test_resume_skips_same_settings_and_overwrite_redoes(original, certified, tmp_path):
    db = copy_db(certified[0], tmp_path / "again.db")
    before = table_rows(db)
    res = certify_project(str(db), settings=CertifySettings(**FAST))
    assert res.results == [] and len(res.already_done) == len(certified[1].results)
    assert table_rows(db) == before
    # a different setting redoes the pairs; the backup keeps the *original* row
    pid = certified[1].results[0].pair_id
    i1, i2 = image_ids_from_pair_id(pid)
    res = certify_project(str(db), settings=CertifySettings(**{**FAST, "gap_tol": 0.1}), pairs=[(i1, i2)])
    assert [r.pair_id for r in res.results] == [pid]
    res = certify_project(str(db), settings=CertifySettings(**FAST), pairs=[(i1, i2)], overwrite=True)
    assert [r.pair_id for r in res.results] == [pid]
    # after restore the table equals the untouched original (not an earlier certinit output)
    restore(str(db))
    assert table_rows(db) == table_rows(original)


def test_killed_run_resumes_to_the_same_table(original, certified, tmp_path):
    db = copy_db(original, tmp_path / "kill.db")
    args = ["certify", db, *CLI_FAST, "--workers", "1", "--batch-size", "1"]
    p = popen_cli(*args)
    deadline = time.time() + 120
    n = 0
    while time.time() < deadline and p.poll() is None:
        try:
            con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=0.1)
            n = con.execute("SELECT count(*) FROM certinit_certificates").fetchone()[0]
            con.close()
        except sqlite3.Error:
            n = 0
        if n >= 2:
            break
        time.sleep(0.05)
    assert p.poll() is None, "run finished before it could be killed; make the project bigger"
    p.send_signal(signal.SIGKILL)
    p.wait()
    # consistent after the kill: every written geometry has its certificate and backup
    con = sqlite3.connect(db)
    ncert = con.execute("SELECT count(*) FROM certinit_certificates WHERE geometry_written=1").fetchone()[0]
    nbk = con.execute("SELECT count(*) FROM certinit_backup").fetchone()[0]
    con.close()
    assert 0 < ncert == nbk < len(certified[1].results)
    r = cli(*args)
    assert r.returncode == 0, r.stderr
    assert table_rows(db) == table_rows(certified[0])
    assert table_rows(db, "certinit_backup")[0][:2] == table_rows(certified[0], "certinit_backup")[0][:2]
    restore(str(db))
    assert table_rows(db) == table_rows(original)


def test_incremental_and_global_mapping_still_run(certified, tmp_path):
    db = copy_db(certified[0], tmp_path / "map.db")
    (tmp_path / "images").mkdir()
    opts = pycolmap.IncrementalPipelineOptions()
    opts.extract_colors = False
    opts.random_seed = 0
    opts.mapper.init_min_tri_angle = 4.0
    recs = pycolmap.incremental_mapping(str(db), str(tmp_path / "images"), str(tmp_path / "inc"), opts)
    assert recs and max(r.num_reg_images() for r in recs.values()) >= 3
    gopts = pycolmap.GlobalPipelineOptions()
    gopts.random_seed = 0
    grecs = pycolmap.global_mapping(str(db), str(tmp_path / "images"), str(tmp_path / "glob"), gopts)
    assert grecs and max(r.num_reg_images() for r in grecs.values()) >= 3
    # certinit tables survive COLMAP opening the database
    assert "certinit_certificates" in tables(db)


def test_bad_pairs_are_recorded_not_fatal(original, tmp_path):
    """NaN keypoints, duplicates, matches past the keypoints, too few valid points."""
    db = copy_db(original, tmp_path / "bad.db")
    proj = read_project(db)
    pids = sorted(proj.geometries)
    # pair A: matches index past the keypoint arrays
    a = pids[0]
    m = get_inliers(db, a)
    m[3, 0] = 10 ** 6
    set_inliers(db, a, m)
    # pair B: all but 10 correspondences have NaN keypoints -> too few valid
    b = pids[-1]
    i1, _ = image_ids_from_pair_id(b)
    mb = get_inliers(db, b)
    kp = get_keypoints(db, i1)
    kp[mb[10:, 0], :2] = np.nan
    set_keypoints(db, i1, kp)
    orig_rows = {r[1]: r for r in table_rows(db)}
    name = lambda pid, k: proj.images[image_ids_from_pair_id(pid)[k]].name  # noqa: E731
    r = cli("certify", db, *CLI_FAST, "--pair", name(a, 0), name(a, 1), "--pair", name(b, 1), name(b, 0))
    assert r.returncode == 0, r.stderr
    rows = {x["pair_id"]: x for x in read_certificates(str(db))}
    assert rows[a]["status"] == "SKIPPED" and "index past the keypoint arrays" in rows[a]["reason"]
    assert rows[b]["status"] == "SKIPPED" and "too few valid correspondences" in rows[b]["reason"]
    assert json.loads(rows[b]["dropped_json"]).get("non_finite_keypoint", 0) > 0
    # nothing written for those pairs
    now = {r[1]: r for r in table_rows(db)}
    assert now[a] == orig_rows[a] and now[b] == orig_rows[b]


@pytest.mark.parametrize("kind", ["missing", "not_sqlite", "not_colmap", "directory", "locked", "pairs_file",
                                  "bad_pair"])
def test_cli_bad_input_one_line_nothing_written(kind, original, tmp_path):
    db = copy_db(original, tmp_path / "db.db")
    extra = []
    holder = None
    if kind == "missing":
        target = tmp_path / "nope.db"
    elif kind == "not_sqlite":
        target = tmp_path / "junk.db"
        target.write_bytes(b"\x00garbage" * 100)
    elif kind == "not_colmap":
        target = tmp_path / "plain.db"
        con = sqlite3.connect(target)
        con.execute("CREATE TABLE t (x)")
        con.commit()
        con.close()
    elif kind == "directory":
        target = tmp_path
    elif kind == "locked":
        target = db
        holder = subprocess.Popen([sys.executable, "-c", (
            "import sqlite3, sys, time; c = sqlite3.connect(sys.argv[1], isolation_level=None); "
            "c.execute('BEGIN EXCLUSIVE'); print('locked', flush=True); time.sleep(60)"), str(db)],
            stdout=subprocess.PIPE, text=True)
        assert holder.stdout.readline().strip() == "locked"
    elif kind == "pairs_file":
        target = db
        pf = tmp_path / "pairs.txt"
        names = [i.name for i in read_project(db).images.values()]
        pf.write_text(f"{names[0]} {names[1]}\n{names[0]} ghost.jpg\n")
        extra = ["--pairs", pf]
    else:
        target = db
        extra = ["--pair", "ghost.jpg", "other.jpg"]
    before = file_bytes(target) if target.is_file() else None
    content = db_content(target) if kind in ("pairs_file", "bad_pair") else None
    try:
        r = cli("certify", target, *CLI_FAST, *extra)
    finally:
        if holder is not None:
            holder.kill()
            holder.wait()
    err = r.stderr.strip()
    assert r.returncode == (3 if kind == "locked" else 2), (r.returncode, err)
    assert len(err.splitlines()) == 1 and err.startswith("certinit: error:"), err
    if kind == "pairs_file":
        assert "pairs.txt:2" in err and "ghost.jpg" in err
    if content is not None:
        # pycolmap has read the file: no table or schema changed (its open() bumps only the
        # SQLite header's change counter)
        assert db_content(target) == content
    elif before is not None:
        assert file_bytes(target) == before  # rejected before anything opened it: byte-identical
    if kind == "missing":
        assert not target.exists()


def test_cli_dry_run_and_report(certified, original, tmp_path):
    db = copy_db(original, tmp_path / "dry.db")
    before = table_rows(db)
    pid = certified[1].results[0].pair_id
    i1, i2 = image_ids_from_pair_id(pid)
    r = cli("certify", db, *CLI_FAST, "--dry-run", "--pair", i1, i2)
    assert r.returncode == 0, r.stderr
    assert table_rows(db) == before and "certinit_certificates" not in tables(db)
    r = cli("report", certified[0], "--json", "-", "--worst", "2")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    counts = {st: sum(r.status == st for r in certified[1].results) for st in ("OPTIMAL", "AMBIGUOUS")}
    assert s["pairs"] == len(certified[1].results)
    assert s["by_status"]["OPTIMAL"] == counts["OPTIMAL"] and s["by_status"]["AMBIGUOUS"] == counts["AMBIGUOUS"]
    assert sum(len(v) for v in s["worst_by_status"].values()) <= 2 * len(s["worst_by_status"])
    assert len(s["worst_upper_bound"]) == 2
    csv_path = tmp_path / "c.csv"
    r = cli("report", certified[0], "--csv", csv_path)
    assert r.returncode == 0 and "by status" in r.stdout
    assert len(csv_path.read_text().splitlines()) == s["pairs"] + 1


def test_cli_no_verified_pairs_is_bad_input_with_a_hint(original, tmp_path):
    db = copy_db(original, tmp_path / "empty.db")
    con = sqlite3.connect(db)
    con.execute("DELETE FROM two_view_geometries")
    con.commit()
    con.close()
    before = table_rows(db)
    for extra in ([], ["--dry-run"]):
        r = cli("certify", db, "-q", "--no-progress", *extra)
        assert r.returncode == 2, r.stderr
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("certinit: error: ") and "no verified image pairs" in lines[0]
        assert "geometric verification" in lines[0]
    # nothing written (byte identity of read-only runs is issue 12's item 4: pycolmap's open changes the header)
    assert table_rows(db) == before and "certinit_certificates" not in tables(db)


def test_cli_refuses_json_and_csv_both_on_stdout(certified):
    r = cli("report", certified[0], "--json", "-", "--csv", "-")
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip().startswith("certinit: error: ") and "stdout" in r.stderr


def test_a_numerical_error_is_never_written():
    """NUMERICAL_ERROR (the pose's exact error is NaN) certifies nothing: no geometry, also under --write all."""
    import numpy as np

    from certinit.runner.pair import CertifySettings, PairResult

    r = PairResult(pair_id=1, image_id1=1, image_id2=2, name1="a", name2="b", status="NUMERICAL_ERROR",
                   rotation=np.eye(3), translation=np.array([1.0, 0.0, 0.0]), upper_bound_rad=float("nan"),
                   lower_bound_rad=0.0, focal_px=800.0)
    for write in ("pinned", "all"):
        written, reason = r.geometry_decision(CertifySettings(write=write))
        assert not written and reason is not None and "numerical error" in reason
