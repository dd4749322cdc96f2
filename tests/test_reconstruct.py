"""The reconstruction hook (certinit.reconstruct) on pycolmap-generated projects.

Every reconstruction is checked against the generator's ground truth, not only against certinit's own
numbers; COLMAP's default initialisation is run side by side where the test is about the difference.
"""

from __future__ import annotations

import sqlite3

import numpy as np
import pycolmap
import pytest

from certinit.runner.pair import CertifySettings

from certinit.runner.project import certify_project
from certinit.reconstruct import (NoInitialPairError, choose_initial_pair, pose_difference_deg, reconstruct,
                                  relative_pose_in_model)

from colmap_helpers import cli, copy_db, db_content
from reconstruct_helpers import (add_moving_object, gt_relative_pose, most_matched_pair,
                                 pose_errors_deg, posed_project, synth_project)

pycolmap.logging.minloglevel = 2
#: on-demand certification settings of these tests (looser gap: the choice needs pose and UB only)
# Write-back mechanics on every pair: --write all, optimised past any witness (as the API does by default).
FAST = CertifySettings(gap_tol=0.1, time_limit_s=30.0, write="all", stop_if_ambiguous=False)


def inc_options(**kw) -> "pycolmap.IncrementalPipelineOptions":
    o = pycolmap.IncrementalPipelineOptions()
    o.extract_colors = False
    o.random_seed = 0
    # One thread: COLMAP's multi-threaded estimation is not reproducible from run to run even with a fixed seed
    # (the moving-object test once saw COLMAP pick another initial pair in a full-suite run).
    o.num_threads = 1
    for k, v in kw.items():
        setattr(o, k, v)
    return o


@pytest.fixture(scope="module")
def images(tmp_path_factory):
    return tmp_path_factory.mktemp("images")  # COLMAP needs an (empty) image directory


def test_certified_seed_reconstructs_all_images_and_keeps_the_certified_pose(tmp_path, images):
    db, gt = synth_project(str(tmp_path / "p"), frames=8, points=150, noise_px=0.5, seed=3)
    # 10 candidates: on this generator the pairs with the most inliers are forward motions, and a few of the
    # others are AMBIGUOUS at the default 2° / 10° thresholds (witnesses confirmed in test_region.py).
    res = reconstruct(db, images, tmp_path / "out", options=inc_options(), settings=FAST,
                      choose_options=dict(candidates=10), strict=True)
    c = res.choice.pair
    assert c.status == "OPTIMAL" and c.source == "certified" and c.rejected is None
    assert res.seed_points3D > 50
    assert len(res.reconstructions) == 1 and res.num_registered == 8 == res.num_images
    rec = res.best
    # the seed is the certificate's refined pose (the most accurate one it vouches for: docs/database.md, "The
    # written pose"), and the initial pair's pose in the final model equals it up to bundle adjustment
    seed = c.certificate.refined_cam2_from_cam1
    assert np.allclose(c.cam2_from_cam1.matrix(), seed.matrix(), atol=1e-12)
    final = relative_pose_in_model(rec, c.image_id1, c.image_id2)
    rot, tr = pose_difference_deg(final, seed)
    assert rot < 0.5 and tr < 1.0, (rot, tr)
    assert res.initial_pair_rotation_change_deg == pytest.approx(rot)
    # ... and both the L∞ pose and the seed are close to the generator's truth
    truth = gt_relative_pose(gt, c.image_id1, c.image_id2)
    assert pose_difference_deg(c.certificate.cam2_from_cam1, truth)[0] < 0.5
    assert pose_difference_deg(seed, truth)[0] < 0.5
    max_rot, med_tr, n = pose_errors_deg(rec, gt)
    assert n == 28 and max_rot < 0.5 and med_tr < 1.0, (max_rot, med_tr)
    assert rec.compute_mean_reprojection_error() < 1.0
    assert set(res.timings) >= {"choose", "seed", "mapping", "total"}


def test_moving_object_pair_breaks_colmap_init_but_not_the_certified_one(tmp_path, images):
    """The pair with the most correspondences also sees a rigid moving object (the majority of its stored
    inliers). COLMAP's inlier-count heuristic picks it and its RANSAC re-estimation locks onto the
    object's motion; the certificate's upper bound exposes that the inliers are not one geometry.

    Honest note: with this construction COLMAP's retry logic recovers on many seeds (seeds 0-5 with 150 or
    200 points: it ends with a wrong two-image model in 3 of 12); this seed is one where it does not."""
    db, gt = synth_project(str(tmp_path / "p"), frames=8, points=150, noise_px=0.5, seed=4)
    a, b, n_true = most_matched_pair(db)
    assert add_moving_object(db, a, b, n=250, seed=1) >= 200
    # COLMAP's own choice of initial pair and pose
    with pycolmap.Database.open(db) as d:
        cache = pycolmap.DatabaseCache.create(d, pycolmap.DatabaseCacheOptions(min_num_matches=15))
    mapper = pycolmap.IncrementalMapper(cache)
    mapper.begin_reconstruction(pycolmap.Reconstruction())
    (i1, i2), colmap_pose = mapper.find_initial_image_pair(inc_options().get_mapper(), -1, -1)
    assert {i1, i2} == {a, b}
    colmap_err = pose_difference_deg(colmap_pose, gt_relative_pose(gt, i1, i2))[0]
    assert colmap_err > 10.0, colmap_err
    # COLMAP's default pipeline (one model, as many scripts run it): stuck with the bad seed
    colmap = reconstruct(db, images, tmp_path / "colmap", options=inc_options(multiple_models=False),
                         init="colmap")
    assert colmap.num_registered == 2
    assert pose_errors_deg(colmap.best, gt)[0] > 5.0
    # with multiple models COLMAP keeps that wrong two-image model and starts a second one
    multi = reconstruct(db, images, tmp_path / "multi", options=inc_options(), init="colmap")
    assert len(multi.reconstructions) == 2 and min(r.num_reg_images() for r in multi.reconstructions.values()) == 2
    # certified choice: the pair is rejected by its certified upper bound, another pair seeds the map
    res = reconstruct(db, images, tmp_path / "cert", options=inc_options(multiple_models=False), settings=FAST,
                      choose_options=dict(candidates=10), strict=True)
    bad = next(c for c in res.choice.ranking if {c.image_id1, c.image_id2} == {a, b})
    assert bad.rejected is not None and "upper bound" in bad.rejected
    assert bad.upper_bound_px > 10.0
    assert {res.choice.image_id1, res.choice.image_id2} != {a, b}
    assert res.num_registered == 8
    max_rot, med_tr, _ = pose_errors_deg(res.best, gt)
    assert max_rot < 0.5 and med_tr < 1.0, (max_rot, med_tr)
    print(f"\nCOLMAP init: pair {i1} {i2}, pose {colmap_err:.1f} deg off, {colmap.num_registered}/8 registered; "
          f"certified init: {res.choice.name1} {res.choice.name2}, 8/8, max rotation error {max_rot:.3f} deg")
    assert len(res.reconstructions) == 1


def test_choose_rejects_forward_motion_and_low_triangulation_angle(tmp_path):
    # im1 -> im2: 1.5 units straight ahead (forward motion); im1 -> im3: 0.08 units sideways at ~4 units
    # (triangulation angle ~1 deg); im4: a wide sideways view (the good partner).
    db = posed_project(str(tmp_path / "p"), [(0, 0, 0), (0.05, 0, 1.5), (0.08, 0, 0), (1.5, 0, 0.2)],
                       points=120, seed=2)
    ch = choose_initial_pair(db, min_inliers=50, settings=FAST)
    by = {(c.name1, c.name2): c for c in ch.ranking}
    fwd, narrow = by[("im1.png", "im2.png")], by[("im1.png", "im3.png")]
    assert fwd.rejected and "forward motion" in fwd.rejected and fwd.forward_motion > 0.95
    assert narrow.rejected and "triangulation angle" in narrow.rejected and "forward" not in narrow.rejected
    assert narrow.tri_angle_deg < 4.0 and narrow.forward_motion < 0.2
    assert "im4.png" in (ch.name1, ch.name2) and ch.pair.rejected is None
    # the geometry the chooser used is the truth's (independent: camera centres of the generator)
    t = np.asarray(fwd.cam2_from_cam1.translation)
    R = np.asarray(fwd.cam2_from_cam1.rotation.matrix())
    centre2 = -R.T @ t  # camera 2's centre in camera 1's frame; truth: (0.05, 0, 1.5) / |.|
    truth = np.array([0.05, 0.0, 1.5]) / np.linalg.norm([0.05, 0.0, 1.5])
    assert np.degrees(np.arccos(np.clip(centre2 @ truth, -1, 1))) < 2.0
    assert ch.ranking[0] is ch.pair and ch.within_thresholds and "tightest certified region" in ch.reason


def test_global_mapping_runs_on_certified_poses(tmp_path, images):
    db, gt = synth_project(str(tmp_path / "p"), frames=4, points=100, noise_px=0.5, seed=4)
    plain = reconstruct(db, images, tmp_path / "plain", mapper="global", init="colmap")
    # the generator stores no poses: COLMAP decomposes every pair itself
    assert plain.pose_sources.with_stored_pose == 0 and plain.pose_sources.without_pose == plain.pose_sources.pairs
    cdb = copy_db(tmp_path / "p" / "database.db", tmp_path / "cert" / "database.db")
    # 100 points, 4 frames: the regions of these pairs reach about 2°, so the chooser part uses 5° / 20° thresholds.
    loose = CertifySettings(**{**FAST.as_dict(), "max_rotation_extent_deg": 5.0, "max_translation_extent_deg": 20.0})
    pr = certify_project(str(cdb), settings=loose)
    assert pr.geometries_written == len(pr.selection.pair_ids) == 6
    # the initial-pair chooser reads stored certificates instead of certifying again
    ch = choose_initial_pair(cdb, min_inliers=50, min_tri_angle_deg=4.0, certify_missing=False,
                             max_rotation_extent_deg=5.0, max_translation_extent_deg=20.0)
    assert all(c.source == "database" and c.certificate is None for c in ch.ranking)
    stored = next(r for r in pr.results if r.pair_id == ch.pair_id)
    assert stored.refined is not None  # the chooser reads the refined pose back from the rq* columns
    assert np.allclose(ch.cam2_from_cam1.rotation.matrix(), stored.refined.rotation, atol=1e-9)
    assert ch.upper_bound_rad == stored.upper_bound_rad
    # the certified region is stored with the certificate and read back with it
    assert ch.pair.rotation_extent_deg == stored.rotation_extent_deg
    assert ch.pair.translation_extent_deg == stored.translation_extent_deg
    res = reconstruct(cdb, images, tmp_path / "glob", mapper="global", init="certified", certify_missing=False)
    ps = res.pose_sources
    assert ps.pairs == 6 and ps.with_stored_pose == ps.certified == 6 and ps.without_pose == 0
    assert res.num_registered == 4
    # GLOMAP starts from the certified two-view poses; its multi-view bundle adjustment ends closer to the
    # truth than each two-view L∞ certificate (up to ~0.9 deg off here: 100 points, 0.5 px noise)
    for r in pr.results:
        T = relative_pose_in_model(res.best, r.image_id1, r.image_id2)
        cert_pose = pycolmap.Rigid3d(pycolmap.Rotation3d(r.rotation), r.translation)
        truth = gt_relative_pose(gt, r.image_id1, r.image_id2)
        cert_err = pose_difference_deg(cert_pose, truth)[0]
        assert cert_err < 2.0
        assert pose_difference_deg(T, truth)[0] <= cert_err + 0.1
    max_rot, med_tr, _ = pose_errors_deg(res.best, gt)
    assert max_rot < 0.5 and med_tr < 1.0
    assert res.database_used == str(cdb)

    # --init colmap on a certified database maps COLMAP's own geometries (restored on a temporary copy)
    own = reconstruct(cdb, images, tmp_path / "own", mapper="global", init="colmap")
    assert own.database_used == "<temporary copy>" and own.pose_sources.certified == 0
    assert own.pose_sources.with_stored_pose == 0 and own.num_registered == 4

    # a pair without a certificate is certified on demand, on a temporary copy: the database stays as it was
    pdb = copy_db(cdb, tmp_path / "partial" / "database.db")
    con = sqlite3.connect(pdb)
    con.execute("DELETE FROM certinit_certificates WHERE pair_id = ?", (pr.results[0].pair_id,))
    con.commit()
    con.close()
    before = db_content(pdb)
    auto = reconstruct(pdb, images, tmp_path / "auto", mapper="global", init="certified", settings=FAST)
    assert auto.database_used == "<temporary copy>" and db_content(pdb) == before
    assert "certify" in auto.timings and auto.pose_sources.certified == auto.pose_sources.pairs == 6
    assert auto.num_registered == 4

    # The stored poses are what GLOMAP's rotation averaging starts from: without the final bundle adjustment
    # (which repairs a lot on this easy scene), rotating every stored pose by ~20 deg ruins the model, and
    # the certified poses give a model close to the truth.
    bogus = copy_db(cdb, tmp_path / "bogus" / "database.db")
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation
    with pycolmap.Database.open(str(bogus)) as d:
        ids, tvgs = d.read_two_view_geometries()
        for pid, g in zip(ids, tvgs):
            dR = Rotation.from_rotvec(np.radians(20.0) * rng.normal(size=3) / np.sqrt(3)).as_matrix()
            P = g.cam2_from_cam1
            g.cam2_from_cam1 = pycolmap.Rigid3d(pycolmap.Rotation3d(dR @ P.rotation.matrix()), P.translation)
            d.update_two_view_geometry(int(pid) // 2147483647, int(pid) % 2147483647, g)
    errs = {}
    for name, path in (("certified", cdb), ("bogus", bogus)):
        o = pycolmap.GlobalPipelineOptions()
        o.random_seed = 0
        o.mapper.skip_bundle_adjustment = True
        o.mapper.skip_retriangulation = True
        recs = pycolmap.global_mapping(str(path), str(images), str(tmp_path / f"noba-{name}"), o)
        errs[name] = pose_errors_deg(max(recs.values(), key=lambda r: r.num_reg_images()), gt)[0]
    assert errs["certified"] < 1.0 and errs["bogus"] > 5.0, errs


def test_cli_reconstruct(tmp_path, images):
    db = posed_project(str(tmp_path / "p"), [(0, 0, 0), (0.08, 0, 0), (1.5, 0, 0.2), (-1.2, 0.3, 0.3)],
                       points=100, seed=3)
    r = cli("reconstruct", db, images, tmp_path / "out", "--init-pair", "im1.png", "im3.png", "--min-inliers",
            "50", "--time-limit", "20")
    assert r.returncode == 0, r.stderr
    assert "4/4 images registered" in r.stdout and "initial pair im1.png im3.png" in r.stdout
    assert (tmp_path / "out" / "0" / "images.bin").exists() and not (tmp_path / "out" / "images.bin").exists()
    assert pycolmap.Reconstruction(str(tmp_path / "out" / "0")).num_reg_images() == 4
    r = cli("reconstruct", db, tmp_path / "no-such-dir", tmp_path / "out2")
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "image directory" in r.stderr
    r = cli("reconstruct", db, images, tmp_path / "out3", "--init-pair", "im1.png", "nope.png")
    assert r.returncode == 2 and "nope.png" in r.stderr


def test_rotation_region_and_triangulation_angles_against_sampling_and_geometry():
    """The two diagnostics of the chooser against direct computation (scipy rotations, explicit points)."""
    from scipy.spatial.transform import Rotation
    from certinit.reconstruct import rotation_region, triangulation_angles

    rng = np.random.default_rng(0)
    R = Rotation.from_rotvec([0.3, -0.2, 0.1]).as_matrix()
    centres = np.array([0.3, -0.2, 0.1]) + rng.normal(0, 0.05, (20, 3))
    halves = rng.uniform(0.001, 0.02, 20)
    ext, vol = rotation_region(R, centres, halves)
    pts = centres[:, None, :] + halves[:, None, None] * rng.uniform(-1, 1, (20, 500, 3))
    ang = (Rotation.from_rotvec(pts.reshape(-1, 3)) * Rotation.from_matrix(R).inv()).magnitude()
    assert ang.max() <= ext and ext - ang.max() < 2 * np.sqrt(3) * halves.max()
    assert vol == pytest.approx(np.sum((2 * halves) ** 3))
    assert rotation_region(R, np.zeros((0, 3)), np.zeros(0)) == (0.0, 0.0)
    # triangulation angles: explicit points seen from two cameras (camera 2 at c, rotated by R2)
    X = rng.uniform([-1, -1, 3], [1, 1, 5], (50, 3))
    c = np.array([1.0, 0.2, 0.1])
    R2 = Rotation.from_rotvec([0.0, -0.2, 0.02]).as_matrix()
    t = -R2 @ c
    r1 = X / np.linalg.norm(X, axis=1, keepdims=True)
    x2 = (X - c) @ R2.T
    r2 = x2 / np.linalg.norm(x2, axis=1, keepdims=True)
    truth = np.arccos(np.einsum("ij,ij->i", X, X - c) / (np.linalg.norm(X, axis=1) * np.linalg.norm(X - c, axis=1)))
    assert np.allclose(triangulation_angles(R2, t / np.linalg.norm(t), r1, r2), truth, atol=1e-9)
    # points behind camera 2 (flip its rays) count as 0
    assert np.all(triangulation_angles(R2, t, r1, -r2) == 0.0)


def test_no_passing_pair_falls_back_to_colmap_unless_strict(tmp_path, images):
    """A user never gets less than plain COLMAP: with thresholds no pair can meet (every pair AMBIGUOUS at 0.01°) and
    the search stopped at the first witness (``stop_if_ambiguous``, certify --decide-only, no extent stage), no
    candidate has a bounded region: the certified chooser finds nothing, reconstruct says why and runs COLMAP's own
    initialisation."""
    db, gt = synth_project(str(tmp_path / "p"), frames=5, points=120, noise_px=0.5, seed=6)
    tight = CertifySettings(gap_tol=0.1, time_limit_s=30.0, max_rotation_extent_deg=0.01,
                            max_translation_extent_deg=0.05, stop_if_ambiguous=True, bound_extents=False)
    res = reconstruct(db, images, tmp_path / "out", options=inc_options(), settings=tight,
                      choose_options=dict(candidates=4, max_rotation_extent_deg=0.01, max_translation_extent_deg=0.05))
    assert res.choice is None and res.fallback_reason and "no initial pair" in res.fallback_reason
    assert res.fallback_summary == "of 4 candidate(s): 4 without a bounded certified region"
    assert res.initialisation == ("COLMAP's own initialisation: no certified initial pair (of 4 candidate(s): 4 "
                                  "without a bounded certified region)")
    assert res.num_registered == 5
    with pytest.raises(NoInitialPairError):
        reconstruct(db, images, tmp_path / "strict", options=inc_options(), settings=tight, strict=True,
                    choose_options=dict(candidates=4, max_rotation_extent_deg=0.01,
                                        max_translation_extent_deg=0.05))


def test_global_pose_sources_count_only_the_geometries_certinit_wrote(tmp_path, images, caplog):
    """Issue 29: bundler_et with certify's defaults writes 1 of 31 geometries (the others keep COLMAP's row); global
    mapping's pose sources say 1 certified, 30 COLMAP's own, warn once about the 30, and reconstruct() logs no
    summary of its own (the caller prints res.summary())."""
    import logging
    import subprocess
    from pathlib import Path

    from certinit.colmap.writer import read_certificates

    shared = Path(__file__).resolve().parents[2] / "shared" / "data" / "real-projects.tar.xz"
    if not shared.exists():
        pytest.skip(f"{shared} not found")
    subprocess.run(["tar", "xJf", str(shared), "-C", str(tmp_path), "bundler_et"], check=True)
    db = str(tmp_path / "bundler_et" / "database.db")
    pr = certify_project(db, settings=CertifySettings(extent_max_cubes=5_000))  # the counts are checked, not extents
    written = sorted(r["pair_id"] for r in read_certificates(db) if r["geometry_written"])
    assert pr.geometries_written == len(written) == 1
    with caplog.at_level(logging.INFO, logger="certinit"):
        res = reconstruct(db, images, tmp_path / "glob", mapper="global", certify_missing=False)
    ps = res.pose_sources
    assert ps.certified == 1 and ps.certified_pair_ids == written and ps.colmap_own == ps.pairs - 1 == 30
    assert ps.not_certified_by_status == {"AMBIGUOUS": 28, "INCONSISTENT": 2}
    assert res.initialisation == "certified poses for 1 of 31 pairs" and "(certified init)" not in res.summary()
    warned = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warned) == 1 and warned[0].startswith("30 of 31 pairs are not certified"), warned
    assert not any("images registered" in r.getMessage() for r in caplog.records)
