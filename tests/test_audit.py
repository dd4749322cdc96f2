"""``certinit audit``: a pycolmap-made reconstruction audited against certified optima (issue 4).

The project is ``pycolmap.synthesize_dataset`` with Gaussian keypoint noise (σ = 0.5 px, f ≈ 1280 px) in the
database, reconstructed by ``pycolmap.incremental_mapping``: a real, bundle-adjusted (L2-optimal) model, whose
L∞ errors must be within a modest ratio of the certified lower bounds. A copy with one image rotated by 3°
about its centre must be flagged, by name, as an image and in every pair it belongs to, and only there.
Independent checks: the model's pair error against a per-correspondence SLSQP minimisation over the 3-D point,
and the image error against pycolmap's own projection of the model's points.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np
import pycolmap
import pytest

from certinit import audit as aud
from certinit.colmap.audit_table import AUDIT_COLUMN_NAMES, AUDIT_TABLE, read_audit
from certinit.colmap.reader import image_ids_from_pair_id

from colmap_helpers import cli, copy_db, db_content, tables

from reconstruct_helpers import synth_project

pycolmap.logging.minloglevel = 2

SETTINGS = aud.AuditSettings(gap_tol=0.1, time_limit_s=15.0)
CLI_SETTINGS = ["--gap-tol", "0.1", "--time-limit", "15", "--no-progress"]
PERTURBED_ID = 3
PERTURB_DEG = 3.0


def _write_model(rec, path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    rec.write(str(path))
    return path


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    """(database, model dir, perturbed model dir, perturbed image name)."""
    d = tmp_path_factory.mktemp("audit_project")
    db, _gt = synth_project(str(d / "p"), frames=5, points=120, noise_px=0.5, seed=3, write_gt=False)
    os.makedirs(d / "p" / "images", exist_ok=True)
    opts = pycolmap.IncrementalPipelineOptions()
    opts.extract_colors = False
    opts.random_seed = 0
    opts.num_threads = 1  # COLMAP's multi-threaded mapping is not reproducible run to run
    recs = pycolmap.incremental_mapping(db, str(d / "p" / "images"), str(d / "p" / "sparse"), opts)
    rec = recs[0]
    assert rec.num_reg_images() == 5
    model = d / "p" / "sparse" / "0"
    # the perturbed copy: image PERTURBED_ID rotated by 3 degrees about its own centre
    img = rec.images[PERTURBED_ID]
    T, C = img.cam_from_world(), img.projection_center()
    Rn = pycolmap.Rotation3d(np.radians(PERTURB_DEG) * np.array([0.0, 1.0, 0.0])) * T.rotation
    rec.frames[img.frame_id].rig_from_world = pycolmap.Rigid3d(Rn, -(Rn.matrix() @ C))
    pert = _write_model(rec, d / "perturbed")
    return Path(db), model, pert, img.name


@pytest.fixture(scope="module")
def untouched(project, tmp_path_factory):
    db0, model, _, _ = project
    db = copy_db(db0, tmp_path_factory.mktemp("audit_untouched") / "database.db")
    before = db_content(db)
    res = aud.audit_reconstruction(str(db), str(model), settings=SETTINGS, keep_data=True)
    return db, res, before


@pytest.fixture(scope="module")
def perturbed_cli(project, tmp_path_factory):
    db0, _, pert, name = project
    d = tmp_path_factory.mktemp("audit_perturbed")
    db = copy_db(db0, d / "database.db")
    before = db_content(db)
    out = cli("audit", "--database", db, "--model", pert, "--json", d / "a.json", "--csv", d / "a.csv",
              "--fail-above", "3", *CLI_SETTINGS)
    return db, d, out, before, name


# --------------------------------------------------------------------------------------
# the untouched model
# --------------------------------------------------------------------------------------
def test_untouched_model_is_near_optimal(untouched):
    _db, res, _ = untouched
    assert len(res.pairs) == 10 and all(it.audited for it in res.pairs), [(it.label, it.reason) for it in res.pairs]
    for it in res.pairs:
        assert it.lower_bound_rad <= it.upper_bound_rad * (1 + 1e-12)
        # the certificate started from the model's pose: it can only improve on it
        assert it.upper_bound_rad <= it.model_error_rad * (1 + 1e-9) + 1e-15
        assert 1.0 <= it.ratio < 2.0, (it.label, it.ratio)
        assert aud.bucket_of(it) in ("within_1pct", "within_10pct", "within_2x")
        assert it.model_error_px == pytest.approx(math.tan(it.model_error_rad) * it.focal_px)
        assert it.excess_rad == pytest.approx(it.model_error_rad - it.lower_bound_rad)
        # the verdict's best error with the model rotation is achieved, hence ≤ the model's own error
        assert it.rotation_best_rad <= it.model_error_rad * (1 + 1e-12)
        if it.rotation_in_region is True:
            assert it.rotation_best_rad <= it.region_threshold_rad
        if it.rotation_in_region is False:
            assert it.rotation_best_rad > it.region_threshold_rad
        assert it.rotation_to_optimum_deg < 1.0
    assert sum(1 for it in res.pairs if it.rotation_in_region) >= 5
    assert not res.exceeding(2.0)


def test_untouched_images_are_near_optimal(untouched):
    _db, res, _ = untouched
    assert len(res.images) == 5
    for it in res.images:
        assert it.audited, (it.label, it.status, it.reason)
        assert it.lower_bound_rad <= it.model_error_rad * (1 + 1e-9)
        assert 1.0 <= it.ratio < 2.0, (it.label, it.ratio)
        # the certified pose's error, recomputed with numpy, is the certificate's UB
        X, rays = it.rays
        T = it.optimum_pose
        Y = X @ np.asarray(T.rotation.matrix()).T + np.asarray(T.translation)
        ang = np.arccos(np.clip(np.einsum("ij,ij->i", rays, Y) / np.linalg.norm(Y, axis=1), -1, 1))
        assert float(ang.max()) == pytest.approx(it.upper_bound_rad, rel=1e-6)


def _angle(a, b):
    return math.atan2(np.linalg.norm(np.cross(a, b)), float(a @ b))


def _brute_pair_error(v, w, R, t):
    """inf over X of max(∠(v, X), ∠(w, R X + t)) by SLSQP on (X, e), from several starts."""
    from scipy.optimize import minimize
    C, u = -R.T @ t, R.T @ w
    s = np.linalg.lstsq(np.c_[v, -u], C, rcond=None)[0]
    best = math.inf
    for X0 in [0.5 * (s[0] * v + C + s[1] * u), 100.0 * v]:
        cons = [{"type": "ineq", "fun": lambda z: z[3] - _angle(v, z[:3])},
                {"type": "ineq", "fun": lambda z: z[3] - _angle(w, R @ z[:3] + t)}]
        e0 = max(_angle(v, X0), _angle(w, R @ X0 + t))
        z = minimize(lambda z: z[3], np.r_[X0, e0], constraints=cons, method="SLSQP",
                     options={"ftol": 1e-15, "maxiter": 500}).x
        best = min(best, max(_angle(v, z[:3]), _angle(w, R @ z[:3] + t)))
    return best


def test_pair_model_error_matches_brute_force(project, untouched):
    """The audited model error of two pairs: the model's relative pose rebuilt from 4x4 matrices, and the
    worst correspondences' errors minimised over the 3-D point by SLSQP (an independent computation)."""
    _db0, model, _, _ = project
    _db, res, _ = untouched
    rec = pycolmap.Reconstruction(str(model))
    M = lambda T: np.vstack([T.matrix(), [0, 0, 0, 1]])  # noqa: E731
    for it in res.pairs[:2]:
        rays1, rays2 = it.rays
        T = M(rec.images[it.image_id2].cam_from_world()) @ np.linalg.inv(M(rec.images[it.image_id1].cam_from_world()))
        R, t = T[:3, :3], T[:3, 3] / np.linalg.norm(T[:3, 3])
        assert np.allclose(it.model_pose.rotation.matrix(), R, atol=1e-10)
        e = aud.relative_pose_error(R, t, rays1, rays2)
        assert float(e.max()) == pytest.approx(it.model_error_rad, rel=1e-12)
        worst = np.argsort(-e)[:2]
        brute = [_brute_pair_error(rays1[i], rays2[i], R, t) for i in worst]
        assert max(brute) == pytest.approx(it.model_error_rad, rel=1e-6)
        # the engine's errors are upper bounds of the infimum (within its 1e-10 verification margin)
        for i, b in zip(worst, brute):
            assert e[i] <= b * (1 + 1e-8)


def test_image_model_error_matches_pycolmap_projection(project, untouched):
    """The image error recomputed from pycolmap's Rigid3d * points and the camera's unprojection of the model's
    own points2D (the audit uses the database keypoints, which equal them)."""
    _db0, model, _, _ = project
    _db, res, _ = untouched
    rec = pycolmap.Reconstruction(str(model))
    for it in res.images:
        img = rec.images[it.image_id1]
        cam = rec.cameras[img.camera_id]
        obs = [(p.xy, rec.points3D[p.point3D_id].xyz) for p in img.points2D if p.has_point3D()]
        xy = np.array([o[0] for o in obs])
        X = np.array([o[1] for o in obs])
        Y = img.cam_from_world() * X
        v = cam.cam_ray_from_img(xy)
        ang = [_angle(v[i], Y[i]) for i in range(len(obs))]
        assert it.num_used == len(obs)
        assert max(ang) == pytest.approx(it.model_error_rad, rel=1e-5)


def test_untouched_db_table_and_colmap_tables_unchanged(untouched):
    db, res, before = untouched
    assert AUDIT_TABLE in tables(db)
    rows = read_audit(str(db))
    assert len(rows) == len(res.items) == res.rows_written
    by_key = {(r["kind"], r["item_id"]): r for r in rows}
    for it in res.items:
        r = by_key[(it.kind, it.item_id)]
        assert r["status"] == it.status and r["image_name1"] == it.name1
        if it.audited:
            assert r["ratio"] == pytest.approx(it.ratio) and r["model_error_rad"] == pytest.approx(it.model_error_rad)
        if it.kind == "pair":
            assert (r["image_id1"], r["image_id2"]) == image_ids_from_pair_id(it.item_id)
        assert json.loads(r["settings"])["gap_tol"] == SETTINGS.gap_tol
    schema0, rows0 = before
    schema1, rows1 = db_content(db)
    assert {k: v for k, v in rows1.items() if k != AUDIT_TABLE} == rows0
    assert [x for x in schema1 if AUDIT_TABLE not in x[1]] == schema0


def test_rerun_replaces_rows_of_the_same_items(project, untouched, tmp_path):
    db0, model, _, _ = project
    db = copy_db(untouched[0], tmp_path / "database.db")
    n0 = len(read_audit(str(db)))
    first = aud.audit_reconstruction(str(db), str(model), pairs="1 2", images="none",
                                     settings=aud.AuditSettings(gap_tol=0.3, time_limit_s=10.0))
    assert [it.item_id for it in first.pairs] == [2147483647 * 1 + 2] and not first.images
    rows = read_audit(str(db))
    assert len(rows) == n0
    r = [r for r in rows if r["kind"] == "pair" and r["item_id"] == first.pairs[0].item_id][0]
    assert json.loads(r["settings"])["gap_tol"] == 0.3


def test_restore_drops_the_audit_table_unless_kept(untouched, tmp_path):
    db0, _res, before = untouched
    schema0, rows0 = before
    kept = copy_db(db0, tmp_path / "kept.db")
    r = cli("restore", str(kept), "--keep-audit")
    assert r.returncode == 0, r.stderr
    assert AUDIT_TABLE in tables(kept)
    assert read_audit(str(kept)) == read_audit(str(db0))
    dropped = copy_db(db0, tmp_path / "dropped.db")
    r = cli("restore", str(dropped))
    assert r.returncode == 0, r.stderr
    schema1, rows1 = db_content(dropped)
    assert rows1 == rows0 and schema1 == schema0  # as before the audit


def test_plots(untouched, tmp_path):
    pytest.importorskip("matplotlib")
    from certinit.audit.plots import write_plots
    _db, res, _ = untouched
    sub = aud.AuditResult(database=res.database, model=res.model, settings=res.settings, pairs=res.pairs[:2],
                          images=res.images[:1], excluded_pairs={}, elapsed_s=0.0)
    paths = write_plots(sub, str(tmp_path / "plots"))
    assert len(paths) == sum(1 for it in sub.items if it.ratio is not None) + 1
    for p in paths:
        assert os.path.getsize(p) > 5000


# --------------------------------------------------------------------------------------
# the perturbed model, through the command line
# --------------------------------------------------------------------------------------
def test_perturbed_pairs_flagged_by_name(perturbed_cli):
    db, d, out, before, name = perturbed_cli
    assert out.returncode == 1, out.stderr  # --fail-above 3 exceeded
    s = json.loads((d / "a.json").read_text())
    pairs = [x for x in s["items"] if x["kind"] == "pair"]
    assert len(pairs) == 10
    for x in pairs:
        involved = name in (x["image_name1"], x["image_name2"])
        if involved:
            assert x["ratio"] > 5.0, x
            assert x["rotation_in_region"] is False, x
            assert x["rotation_to_optimum_deg"] > 1.0
        else:
            assert x["ratio"] < 2.0, x
    worst_pairs = [x for x in s["worst"] if x["kind"] == "pair"][:4]
    assert all(name in (x["image_name1"], x["image_name2"]) for x in worst_pairs)
    assert s["counts"]["pairs"]["above_2x"] == 4
    assert "above ratio 3" in out.stderr and name in out.stderr


def test_perturbed_image_flagged_by_name(perturbed_cli):
    _db, d, out, _, name = perturbed_cli
    s = json.loads((d / "a.json").read_text())
    images = {x["name"]: x for x in s["items"] if x["kind"] == "image"}
    assert images[name]["ratio"] > 5.0
    assert all(x["ratio"] < 2.0 for n, x in images.items() if n != name)
    # The perturbed rotation is proven outside its near-optimal region (region level UB·1.1). The others are
    # decided too: inside exactly when an exactly scored centre reaches that level with the model's rotation (a
    # bundle-adjusted, L2 rotation may well be outside the 10 % region of the L∞ optimum).
    assert images[name]["rotation_in_region"] is False
    for x in images.values():
        assert x["rotation_in_region"] is not None
        assert x["rotation_in_region"] == (x["rotation_best_rad"] <= x["region_threshold_rad"])
    worst_images = [x for x in s["worst"] if x["kind"] == "image"]
    assert worst_images[0]["name"] == name


def test_perturbed_json_csv_and_table(perturbed_cli):
    db, d, out, before, name = perturbed_cli
    s = json.loads((d / "a.json").read_text())
    c = s["counts"]["all"]
    assert c["audited"] + c["not_audited"] == len(s["items"])
    assert c["within_1pct"] <= c["within_10pct"] <= c["within_2x"] <= c["audited"]
    assert c["within_2x"] + c["above_2x"] == c["audited"]
    assert len(s["worst"]) == min(10, c["audited"])
    assert [x["ratio"] for x in s["worst"]] == sorted((x["ratio"] for x in s["worst"]), reverse=True)
    with open(d / "a.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == AUDIT_COLUMN_NAMES
    assert len(rows) - 1 == len(s["items"])
    col = {k: i for i, k in enumerate(rows[0])}
    flagged = [r for r in rows[1:] if r[col["kind"]] == "pair" and r[col["ratio"]] and float(r[col["ratio"]]) > 5]
    assert len(flagged) == 4 and all(name in (r[col["image_name1"]], r[col["image_name2"]]) for r in flagged)
    assert "worst" in out.stdout and name in out.stdout  # the terminal table
    # the database: one audit row per item, COLMAP's tables untouched
    db_rows = read_audit(str(db))
    assert len(db_rows) == len(s["items"])
    schema0, rows0 = before
    schema1, rows1 = db_content(db)
    assert {k: v for k, v in rows1.items() if k != AUDIT_TABLE} == rows0


def test_fail_above_not_exceeded_exits_0(project, tmp_path):
    db0, model, _, _ = project
    db = copy_db(db0, tmp_path / "database.db")
    out = cli("audit", "--database", db, "--model", model, "--pairs", "1 2", "--images", "none",
              "--fail-above", "3", "--gap-tol", "0.3", "--time-limit", "10", "--no-progress", "--dry-run")
    assert out.returncode == 0, out.stderr
    assert "not stored (--dry-run)" in out.stdout
    assert AUDIT_TABLE not in tables(db)


# --------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------
def test_missing_model_directory(project, tmp_path):
    db0, _, _, _ = project
    db = copy_db(db0, tmp_path / "database.db")
    before = db.read_bytes()
    out = cli("audit", "--database", db, "--model", tmp_path / "nope", "--no-progress")
    assert out.returncode == 2
    assert out.stderr.strip().splitlines()[-1] == f"certinit: error: {tmp_path / 'nope'}: no such model directory"
    assert db.read_bytes() == before


def test_not_a_model_and_missing_database(project, tmp_path):
    db0, model, _, _ = project
    (tmp_path / "empty").mkdir()
    out = cli("audit", "--database", db0, "--model", tmp_path / "empty", "--no-progress")
    assert out.returncode == 2 and "not a COLMAP model (no cameras.bin or cameras.txt)" in out.stderr
    out = cli("audit", "--database", tmp_path / "no.db", "--model", model, "--no-progress")
    assert out.returncode == 2 and "no such file" in out.stderr
    assert not (tmp_path / "no.db").exists()


def test_image_of_the_model_not_in_database(project, tmp_path):
    db0, model, _, _ = project
    db = copy_db(db0, tmp_path / "database.db")
    rec = pycolmap.Reconstruction(str(model))
    rec.images[2].name = "stranger.png"
    bad = _write_model(rec, tmp_path / "renamed")
    before = db_content(db)
    out = cli("audit", "--database", db, "--model", bad, "--no-progress")
    assert out.returncode == 2
    assert "image 'stranger.png' (id 2) of the model is not in the database" in out.stderr
    assert len(out.stderr.strip().splitlines()) <= 2
    assert db_content(db) == before


def test_unknown_or_unregistered_selection(project, tmp_path):
    db0, model, _, _ = project
    db = copy_db(db0, tmp_path / "database.db")
    out = cli("audit", "--database", db, "--model", model, "--images", "nope.png", "--no-progress")
    assert out.returncode == 2 and "unknown image 'nope.png'" in out.stderr
    out = cli("audit", "--database", db, "--model", model, "--pairs", "a b c", "--no-progress")
    assert out.returncode == 2 and "bad item" in out.stderr
    assert AUDIT_TABLE not in tables(db)


def test_selection_syntax(tmp_path):
    assert aud.parse_pairs_spec(None) is None and aud.parse_pairs_spec("all") is None
    assert aud.parse_pairs_spec("none") == []
    assert aud.parse_pairs_spec("a.jpg b.jpg, c.jpg") == [("a.jpg", "b.jpg"), ("c.jpg", None)]
    f = tmp_path / "pairs.txt"
    f.write_text("# comment\na.jpg b.jpg extra\n\n3 4\n")
    assert aud.parse_pairs_spec(str(f)) == [("a.jpg", "b.jpg"), ("3", "4")]
    assert aud.parse_images_spec("x.png, 7") == ["x.png", "7"]
    assert aud.parse_images_spec("NONE") == [] and aud.parse_images_spec(None) is None


def test_ratio_definition():
    it = aud.AuditItem(kind="pair", item_id=1, image_id1=1, name1="a", image_id2=2, name2="b", status="OPTIMAL",
                       model_error_rad=2e-3, lower_bound_rad=1e-3, upper_bound_rad=1.05e-3, ratio_floor_rad=1e-6)
    assert it.ratio == pytest.approx(2.0) and aud.bucket_of(it) == "within_2x"
    it.lower_bound_rad = 0.0
    assert it.ratio == pytest.approx(2e-3 / 1e-6)
    it.model_error_rad = 5e-7  # both below the floor: as good as optimal
    assert it.ratio == 1.0 and aud.bucket_of(it) == "within_1pct"
    it.status = "FAILED"
    assert it.ratio is None and aud.bucket_of(it) == "not_audited"


# --------------------------------------------------------------------------------------
# issue 29: certify's verdict beside the audit's, one name per threshold, the match that sets a pair's error
# --------------------------------------------------------------------------------------
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "real-projects.tar.xz"


@pytest.fixture(scope="module")
def kermit(tmp_path_factory):
    if not SHARED.exists():
        pytest.skip(f"{SHARED} not found (the shared data lives beside the repository)")
    import subprocess
    d = tmp_path_factory.mktemp("real29")
    subprocess.run(["tar", "xJf", str(SHARED), "-C", str(d), "kermit"], check=True)
    return d / "kermit"


def test_audit_shows_certifys_verdict_and_the_worst_match(kermit, tmp_path):
    """kermit004/005 and kermit000/006: certify proves them INCONSISTENT at τ = 4 px; the audit certifies their L∞
    optimum (OPTIMAL, LB above 4 px) and must say certify's verdict beside its own. kermit000/006's model error
    (57.9 px) is one match's: every other match is within 2 px."""
    import sqlite3

    db = copy_db(kermit / "database.db", tmp_path / "database.db")
    pairs = [("kermit004.jpg", "kermit005.jpg"), ("kermit000.jpg", "kermit006.jpg"), ("kermit002.jpg", "kermit004.jpg")]
    c = cli("certify", db, *[a for p in pairs for a in ("--pair", *p)], "--no-progress", "-q")
    assert c.returncode == 0, c.stderr
    con = sqlite3.connect(db)
    status = {(r[0], r[1]): r[2] for r in con.execute(
        "SELECT image_name1, image_name2, status FROM certinit_certificates")}
    con.close()
    assert status[pairs[0]] == status[pairs[1]] == "INCONSISTENT" and status[pairs[2]] == "AMBIGUOUS", status
    r = cli("audit", db, "--model", kermit / "sparse" / "0", "--images", "none", "--no-progress",
            "--pairs", ", ".join(" ".join(p) for p in pairs), "--csv", tmp_path / "a.csv",
            "--json", tmp_path / "a.json")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    rows = {(ln.split()[1], ln.split()[2]): ln.split() for ln in out.splitlines() if ln.startswith("  pair ")}
    for p in pairs:
        assert rows[p][-2:] == ["OPTIMAL", status[p]], rows[p]  # 'audit' and 'certify' columns
    assert "2 audited pairs certify proved INCONSISTENT" in out, out
    assert "kermit004.jpg kermit005.jpg certify tau 4 px; audit LB 11.5" in out, out
    # one name per threshold: the audit's UB*(1+region_tol) is the region level, certify's tau is certify's
    assert "tau = UB" not in out and "the region level UB*(1+0.1)" in out
    # the worst match of a pair, by its index among the used matches (explain's numbering) and keypoints
    s = json.loads((tmp_path / "a.json").read_text())
    items = {(x["image_name1"], x["image_name2"]): x for x in s["items"]}
    w = items[pairs[1]]
    assert w["worst_error_px"] == pytest.approx(w["model_error_px"]) and w["next_worst_error_px"] < 2.0
    assert (f"kermit000.jpg kermit006.jpg match #{w['worst_match_index']} (keypoints {w['worst_keypoint1']} <-> "
            f"{w['worst_keypoint2']}): {w['worst_error_px']:.3f} px; the other 14 <= ") in out, out
    from certinit.colmap.reader import read_project
    proj = read_project(str(db))
    geo = next(g for g in proj.geometries.values()
               if {proj.images[g.image_id1].name, proj.images[g.image_id2].name} == set(pairs[1]))
    assert [w["worst_keypoint1"], w["worst_keypoint2"]] in geo.inlier_matches.tolist()
    # the CSV: certify's status per pair, and created_at filled in
    with open(tmp_path / "a.csv", newline="") as fh:
        csv_rows = list(csv.DictReader(fh))
    assert {(x["image_name1"], x["image_name2"]): x["certificate_status"] for x in csv_rows} == status
    assert all(x["created_at"] for x in csv_rows)
    stored = {(x["image_name1"], x["image_name2"]): x for x in read_audit(str(db))}
    assert {k: v["certificate_status"] for k, v in stored.items()} == status
    assert stored[pairs[1]]["worst_match_index"] == w["worst_match_index"]


def test_an_audit_table_of_an_earlier_certinit_gains_the_new_columns(tmp_path):
    import sqlite3

    from certinit.colmap.audit_table import write_audit_rows

    db = copy_db(Path(__file__).resolve().parents[1] / "sample_data" / "database.db", tmp_path / "database.db")
    con = sqlite3.connect(db)
    con.execute(f"CREATE TABLE {AUDIT_TABLE} (kind TEXT NOT NULL, item_id INTEGER NOT NULL, status TEXT NOT NULL, "
                "settings TEXT NOT NULL, created_at TEXT, PRIMARY KEY (kind, item_id))")
    con.execute(f"INSERT INTO {AUDIT_TABLE} VALUES ('pair', 1, 'OPTIMAL', '{{}}', 'then')")
    con.commit()
    con.close()
    write_audit_rows(str(db), [dict(kind="pair", item_id=2, status="OPTIMAL", settings="{}",
                                    certificate_status="INCONSISTENT", worst_match_index=7)])
    rows = {r["item_id"]: r for r in read_audit(str(db))}
    assert rows[1]["certificate_status"] is None and rows[1]["created_at"] == "then"
    assert rows[2]["certificate_status"] == "INCONSISTENT" and rows[2]["worst_match_index"] == 7
