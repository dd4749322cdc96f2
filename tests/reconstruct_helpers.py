"""Generated COLMAP projects for the reconstruction hook (tests/test_reconstruct.py, benchmarks/reconstruct.py).

Every project comes from ``pycolmap.synthesize_dataset`` (keypoints, raw matches, verified inlier matches,
ground-truth model), with Gaussian keypoint noise from ``pycolmap.synthesize_noise``; the ground truth is
returned (and optionally written) so results are checked against the generator, never against certinit.
"""

from __future__ import annotations

import os
import shutil
from typing import Optional, Tuple

import numpy as np

MAX_IMAGE_ID = 2147483647


def synth_project(out_dir: str, *, frames: int = 8, rigs: int = 1, points: int = 200, noise_px: float = 0.5,
                  seed: int = 0, write_gt: bool = True):
    """``out_dir/database.db`` (overwritten) and the ground-truth pycolmap.Reconstruction.

    SIMPLE_RADIAL cameras with a focal prior, noise-free raw matches = verified inliers (no outliers),
    keypoints perturbed by ``noise_px`` (σ, pixels)."""
    import pycolmap

    pycolmap.logging.minloglevel = 2
    pycolmap.set_random_seed(seed)
    shutil.rmtree(out_dir, ignore_errors=True)
    os.makedirs(out_dir)
    db_path = os.path.join(out_dir, "database.db")
    so = pycolmap.SyntheticDatasetOptions()
    so.num_rigs, so.num_cameras_per_rig, so.num_frames_per_rig = rigs, 1, frames
    so.num_points3D = points
    so.camera_has_prior_focal_length = True
    so.two_view_geometry_has_relative_pose = False
    so.inlier_match_ratio = 1.0
    so.num_points2D_without_point3D = 0
    with pycolmap.Database.open(db_path) as db:
        gt = pycolmap.synthesize_dataset(so, db)
        if noise_px > 0:
            no = pycolmap.SyntheticNoiseOptions()
            no.point2D_stddev = float(noise_px)
            noisy = pycolmap.Reconstruction(gt)
            pycolmap.synthesize_noise(no, noisy, db)  # perturbs the database keypoints only (poses untouched)
    if write_gt:
        gdir = os.path.join(out_dir, "gt")
        os.makedirs(gdir, exist_ok=True)
        gt.write(gdir)
    return db_path, gt


def most_matched_pair(db_path: str) -> Tuple[int, int, int]:
    """(image_id1, image_id2, inliers) of the verified pair with the most inlier matches."""
    import pycolmap
    with pycolmap.Database.open(db_path) as db:
        ids, tvgs = db.read_two_view_geometries()
        counts = {int(p): len(g.inlier_matches) for p, g in zip(ids, tvgs)}
    best = max(sorted(counts), key=counts.get)
    return best // MAX_IMAGE_ID, best % MAX_IMAGE_ID, counts[best]


def add_moving_object(db_path: str, image_id1: int, image_id2: int, *, n: int = 300, seed: int = 0,
                      noise_px: float = 0.5) -> int:
    """Add a rigid "moving object" that only images ``image_id1`` and ``image_id2`` see.

    ``n`` new keypoints in each image are the projections of points 1.6-2.4 (camera-1 units) in front of
    camera 1, seen by camera 2 under an apparent motion that is NOT the images' true relative pose (a
    converging 0.9-unit sideways baseline). Their matches are appended to the pair's raw matches and to its
    verified inlier matches: the pair then has the most correspondences of the project (COLMAP's
    initial-pair heuristic), and the majority of them describe the wrong motion. Returns the number added.
    """
    import pycolmap
    rng = np.random.default_rng(seed)
    with pycolmap.Database.open(db_path) as db:
        cam1 = db.read_camera(db.read_image(image_id1).camera_id)
        cam2 = db.read_camera(db.read_image(image_id2).camera_id)
        c = np.array([0.9, 0.1, 0.0])  # centre of camera 2 for the object, camera-1 frame
        z = np.array([0.0, 0.0, 2.0]) - c
        z /= np.linalg.norm(z)
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z])
        X = np.c_[rng.uniform(-0.5, 0.5, (4 * n, 2)), rng.uniform(1.6, 2.4, 4 * n)]
        X2 = (X - c) @ R.T
        x1 = cam1.img_from_cam(X)
        x2 = cam2.img_from_cam(X2)
        ok = (X2[:, 2] > 0) & np.isfinite(x1).all(1) & np.isfinite(x2).all(1)
        for xy, cam in ((x1, cam1), (x2, cam2)):
            ok &= (xy[:, 0] > 1) & (xy[:, 0] < cam.width - 1) & (xy[:, 1] > 1) & (xy[:, 1] < cam.height - 1)
        x1, x2 = x1[ok][:n], x2[ok][:n]
        k = x1.shape[0]
        kp1, kp2 = db.read_keypoints(image_id1), db.read_keypoints(image_id2)

        def pad(kp, xy):
            extra = np.zeros((xy.shape[0], kp.shape[1]), np.float32)
            extra[:, :2] = xy + rng.normal(0.0, noise_px, xy.shape)
            return np.r_[kp, extra].astype(np.float32)

        db.update_keypoints(image_id1, pad(kp1, x1))
        db.update_keypoints(image_id2, pad(kp2, x2))
        new = np.c_[len(kp1) + np.arange(k), len(kp2) + np.arange(k)].astype(np.uint32)
        g = db.read_two_view_geometry(image_id1, image_id2)
        g.inlier_matches = np.r_[g.inlier_matches, new].astype(np.uint32)
        db.update_two_view_geometry(image_id1, image_id2, g)
    return k


def gt_relative_pose(gt, image_id1: int, image_id2: int):
    """Ground-truth cam2_from_cam1 (pycolmap.Rigid3d, unit translation)."""
    import pycolmap
    T = gt.images[image_id2].cam_from_world() * gt.images[image_id1].cam_from_world().inverse()
    t = np.asarray(T.translation, float)
    return pycolmap.Rigid3d(T.rotation, t / np.linalg.norm(t))


def pose_errors_deg(rec, gt) -> Tuple[float, float, int]:
    """(max relative-rotation error, median relative-translation-direction error in degrees, #pairs) over
    every pair of images registered in ``rec`` (gauge-free comparison with the ground truth)."""
    from certinit.reconstruct import pose_difference_deg
    ids = sorted(int(i) for i in rec.reg_image_ids())
    rot, tr = [], []
    for a in range(len(ids)):
        for b in range(a + 1, len(ids)):
            i, j = ids[a], ids[b]
            est = rec.images[j].cam_from_world() * rec.images[i].cam_from_world().inverse()
            r, t = pose_difference_deg(est, gt_relative_pose(gt, i, j))
            rot.append(r)
            tr.append(t)
    if not rot:
        return float("nan"), float("nan"), 0
    return float(np.max(rot)), float(np.median(tr)), len(rot)


def model_with(recs, image_id1: int, image_id2: int) -> Optional[object]:
    """The largest model of ``recs`` in which both images are registered."""
    best = None
    for r in recs.values():
        reg = set(int(i) for i in r.reg_image_ids())
        if image_id1 in reg and image_id2 in reg and (best is None or r.num_reg_images() > best.num_reg_images()):
            best = r
    return best


def posed_project(out_dir: str, centres, *, look_at=(0.0, 0.0, 4.0), points: int = 300, noise_px: float = 0.5,
                  seed: int = 0, focal: float = 1000.0, width: int = 1024, height: int = 768) -> str:
    """A database with one PINHOLE camera (focal prior) and an image at each of ``centres`` (world frame),
    every camera looking at ``look_at``; ``points`` random 3-D points in a 2-unit box around it. Keypoints are
    noisy projections; every pair with ≥ 15 common points gets a CALIBRATED two-view geometry whose inliers
    are exactly those matches (as COLMAP would verify them on clean data). Image i is named ``im{i}.png``
    (ids 1..n in order). Returns the database path."""
    import pycolmap
    rng = np.random.default_rng(seed)
    shutil.rmtree(out_dir, ignore_errors=True)
    os.makedirs(out_dir)
    db_path = os.path.join(out_dir, "database.db")
    target = np.asarray(look_at, float)
    X = target + rng.uniform(-1.0, 1.0, (points, 3))
    with pycolmap.Database.open(db_path) as db:
        cam = pycolmap.Camera(model="PINHOLE", width=width, height=height,
                              params=[focal, focal, width / 2, height / 2], camera_id=1)
        cam.has_prior_focal_length = True
        cid = db.write_camera(cam, use_camera_id=True)
        vis = []
        for i, c in enumerate(centres, 1):
            c = np.asarray(c, float)
            z = target - c
            z /= np.linalg.norm(z)
            x = np.cross([0.0, 1.0, 0.0], z)
            x /= np.linalg.norm(x)
            R = np.stack([x, np.cross(z, x), z])
            Xc = (X - c) @ R.T
            xy = cam.img_from_cam(Xc)
            ok = (Xc[:, 2] > 0) & np.isfinite(xy).all(1) & (xy[:, 0] > 0) & (xy[:, 0] < width) \
                & (xy[:, 1] > 0) & (xy[:, 1] < height)
            img = pycolmap.Image(name=f"im{i}.png", camera_id=cid, image_id=i)
            db.write_image(img, use_image_id=True)
            idx = np.flatnonzero(ok)
            kp = (xy[idx] + rng.normal(0.0, noise_px, (idx.size, 2))).astype(np.float32)
            db.write_keypoints(i, kp)
            vis.append({int(p): k for k, p in enumerate(idx)})
        for a in range(len(centres)):
            for b in range(a + 1, len(centres)):
                common = sorted(set(vis[a]) & set(vis[b]))
                if len(common) < 15:
                    continue
                m = np.array([[vis[a][p], vis[b][p]] for p in common], np.uint32)
                db.write_matches(a + 1, b + 1, m)
                g = pycolmap.TwoViewGeometry()
                g.config = pycolmap.TwoViewGeometryConfiguration.CALIBRATED
                g.inlier_matches = m
                db.write_two_view_geometry(a + 1, b + 1, g)
    return db_path
