#!/usr/bin/env python
"""Build sample_data/database.db: a small, realistic COLMAP project (no images needed).

How it is made (deterministic for a given --seed):

1. ``pycolmap.synthesize_dataset`` creates the scene: ``--rigs`` single-camera rigs with
   ``--frames`` frames each, ``--points`` 3-D points (spread by ``--spread`` to fill the views), images, keypoints, raw matches
   (``inlier_match_ratio`` < 1, so the raw matches contain outliers) and a ground-truth
   reconstruction.
2. The cameras are replaced by realistic, different models (cycling through
   SIMPLE_RADIAL, OPENCV with real distortion, PINHOLE), all with a focal prior.
3. Every keypoint that observes a 3-D point is re-projected through its camera's new
   model and perturbed by Gaussian noise (``--noise`` px, default 0.5); a few per image
   (``--near-threshold`` fraction) get 2.5-3.8 px errors so that they lie close to
   COLMAP's 4 px verification threshold. Keypoints without a 3-D point stay random.
4. The two-view geometries are recomputed by COLMAP itself
   (``pycolmap.geometric_verification`` on the raw matches, default options), so the
   verified inlier sets are what COLMAP would produce.
5. The ground-truth model is written next to the database (``gt/``) for checks.

Usage:  python sample_data/make_sample.py [--out sample_data] [--rigs 3 --frames 3 ...]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys

import numpy as np

CAMERA_MODELS = (
    # name, params builder(width, height) -> params
    ("SIMPLE_RADIAL", lambda w, h: [0.8 * w, w / 2, h / 2, -0.04]),
    ("OPENCV", lambda w, h: [0.75 * w, 0.76 * w, w / 2 + 3.0, h / 2 - 2.0, -0.08, 0.012, 0.0005, -0.0003]),
    ("PINHOLE", lambda w, h: [0.85 * w, 0.85 * w, w / 2, h / 2]),
)


def make_project(out_dir: str, *, rigs: int = 3, frames: int = 2, points: int = 150, noise_px: float = 0.5,
                 spread: float = 2.2,
                 near_threshold: float = 0.02, width: int = 1024, height: int = 768,
                 inlier_match_ratio: float = 0.85, seed: int = 0, write_gt: bool = True) -> str:
    """Create ``out_dir/database.db`` (overwritten) and return its path."""
    import pycolmap

    pycolmap.logging.minloglevel = 2
    pycolmap.set_random_seed(seed)
    rng = np.random.default_rng(seed)
    os.makedirs(out_dir, exist_ok=True)
    db_path = os.path.join(out_dir, "database.db")
    for suffix in ("", "-wal", "-shm"):
        if os.path.exists(db_path + suffix):
            os.remove(db_path + suffix)

    so = pycolmap.SyntheticDatasetOptions()
    so.num_rigs = rigs
    so.num_cameras_per_rig = 1
    so.num_frames_per_rig = frames
    so.num_points3D = points
    so.camera_width, so.camera_height = width, height
    so.camera_has_prior_focal_length = True
    so.inlier_match_ratio = inlier_match_ratio
    so.num_points2D_without_point3D = 20
    so.two_view_geometry_has_relative_pose = False

    with pycolmap.Database.open(db_path) as db:
        rec = pycolmap.synthesize_dataset(so, db)
        cams = {c.camera_id: c for c in db.read_all_cameras()}
        # 2. realistic camera models
        new_cams = {}
        for k, cid in enumerate(sorted(cams)):
            name, params = CAMERA_MODELS[k % len(CAMERA_MODELS)]
            cam = pycolmap.Camera(model=name, width=width, height=height, params=params(width, height),
                                  camera_id=cid)
            cam.has_prior_focal_length = True
            db.update_camera(cam)
            new_cams[cid] = cam
        # 3. spread the scene (synthesize_dataset's points span only ~10 degrees of the
        # views), re-project keypoints through the new models, add noise.  Points now
        # behind a camera or outside its image become random keypoints (outlier matches).
        for p3 in rec.points3D.values():
            p3.xyz = p3.xyz * spread
        for iid, img in rec.images.items():
            cam = new_cams[img.camera_id]
            kp = db.read_keypoints(iid).astype(np.float64)
            T = img.cam_from_world()
            for idx, p2 in enumerate(img.points2D):
                if p2.point3D_id == pycolmap.INVALID_POINT3D_ID or idx >= kp.shape[0]:
                    continue
                X = rec.points3D[p2.point3D_id].xyz
                xy = cam.img_from_cam((T * X[None])[0:1])[0]
                if not (np.all(np.isfinite(xy)) and 0 <= xy[0] <= width and 0 <= xy[1] <= height):
                    kp[idx, :2] = rng.uniform([0, 0], [width, height])
                    continue
                if rng.random() < near_threshold:
                    ang = rng.uniform(0, 2 * np.pi)
                    e = rng.uniform(2.5, 3.8) * np.array([np.cos(ang), np.sin(ang)])
                else:
                    e = rng.normal(0.0, noise_px, 2)
                kp[idx, :2] = xy + e
            db.update_keypoints(iid, kp.astype(np.float32))
        # update the GT model's cameras too
        for cid, cam in new_cams.items():
            rec.cameras[cid] = cam
        db.clear_two_view_geometries()
    # 4. COLMAP's own geometric verification on the raw matches
    pycolmap.geometric_verification(db_path)
    if write_gt:
        gt = os.path.join(out_dir, "gt")
        shutil.rmtree(gt, ignore_errors=True)
        os.makedirs(gt)
        rec.write(gt)
    return db_path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.dirname(os.path.abspath(__file__)))
    ap.add_argument("--rigs", type=int, default=3)
    ap.add_argument("--frames", type=int, default=2)
    ap.add_argument("--points", type=int, default=150)
    ap.add_argument("--spread", type=float, default=2.2)
    ap.add_argument("--noise", type=float, default=0.5)
    ap.add_argument("--near-threshold", type=float, default=0.02)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    path = make_project(a.out, rigs=a.rigs, frames=a.frames, points=a.points, spread=a.spread, noise_px=a.noise,
                        near_threshold=a.near_threshold, seed=a.seed)
    import pycolmap
    with pycolmap.Database.open(path) as db:
        ids, g = db.read_two_view_geometries()
        cfg = [pycolmap.TwoViewGeometryConfiguration(x.config).name for x in g]
        n = [len(x.inlier_matches) for x in g]
        print(f"{path}: {db.num_images()} images, {len(db.read_all_cameras())} cameras, "
              f"{len(ids)} two-view geometries ({', '.join(sorted(set(cfg)))}), "
              f"inliers per pair {min(n) if n else 0}..{max(n) if n else 0}, "
              f"{os.path.getsize(path) / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
