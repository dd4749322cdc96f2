#!/usr/bin/env python
"""An ordinary pycolmap reconstruction script with certinit's hook: a certified initial pair.

Runs on a copy of sample_data/database.db in a temporary directory (the sample has no image files, so
colours are not extracted). Usage:

    python docs/reconstruct_example.py            # a few seconds on 2 cores

What it shows:
1. the one-call hook, ``certinit.reconstruct.reconstruct`` (what ``certinit reconstruct`` runs);
2. the same steps written out inside a plain pycolmap script: choose the pair from certificates, seed
   pycolmap's IncrementalMapper with the certified pose, let ``pycolmap.incremental_mapping`` continue;
3. COLMAP's default initialisation on the same database, for comparison.
"""

from __future__ import annotations

import logging
import os
import shutil
import sys
import tempfile

import pycolmap

from certinit.runner.pair import CertifySettings
from certinit.reconstruct import CHOOSER_SETTINGS, choose_initial_pair, reconstruct, seed_reconstruction

HERE = os.path.dirname(os.path.abspath(__file__))
SAMPLE = os.path.join(HERE, "..", "sample_data", "database.db")


def main() -> int:
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")  # the script owns logging
    pycolmap.logging.minloglevel = 2
    work = tempfile.mkdtemp(prefix="certinit-example-")
    try:
        db = os.path.join(work, "database.db")
        shutil.copyfile(SAMPLE, db)
        images = os.path.join(work, "images")
        os.makedirs(images)

        # Ordinary pycolmap options. The sample's 6 images have ~100-150 inliers per pair, so lower
        # COLMAP's initial-pair minimum (100) a little; the certified chooser reads the same fields.
        opts = pycolmap.IncrementalPipelineOptions()
        opts.extract_colors = False
        opts.random_seed = 0
        opts.mapper.init_min_num_inliers = 60
        # the chooser's settings (to the gap past a witness, the extent stage on: every candidate gets proven
        # extents to be ranked by), with a shorter time limit
        settings = CertifySettings(**{**CHOOSER_SETTINGS.as_dict(), "time_limit_s": 20.0})

        # 1. one call
        res = reconstruct(db, images, os.path.join(work, "hook"), options=opts, settings=settings,
                          choose_options={"candidates": 3})
        print("hook:   ", res.summary())

        # 2. the same, step by step, inside a pycolmap script
        choice = choose_initial_pair(db, min_inliers=opts.mapper.init_min_num_inliers,
                                     min_tri_angle_deg=opts.mapper.init_min_tri_angle,
                                     max_forward_motion=opts.mapper.init_max_forward_motion,
                                     candidates=3, settings=settings)
        for c in choice.ranking:
            print("  candidate", c.line())
        seed = seed_reconstruction(db, opts, choice.image_id1, choice.image_id2, choice.cam2_from_cam1)
        seed_dir = os.path.join(work, "seed")
        os.makedirs(seed_dir)
        seed.write(seed_dir)
        recs = pycolmap.incremental_mapping(db, images, os.path.join(work, "steps"), opts, input_path=seed_dir)
        best = max(recs.values(), key=lambda r: r.num_reg_images())
        print(f"steps:   initial pair {choice.name1} {choice.name2} (certified UB "
              f"{choice.pair.upper_bound_px:.2f} px), {best.num_reg_images()} images, "
              f"{best.num_points3D()} points, {best.compute_mean_reprojection_error():.3f} px")

        # 3. COLMAP's default initialisation
        recs = pycolmap.incremental_mapping(db, images, os.path.join(work, "colmap"), opts)
        best = max(recs.values(), key=lambda r: r.num_reg_images())
        print(f"COLMAP:  {best.num_reg_images()} images, {best.num_points3D()} points, "
              f"{best.compute_mean_reprojection_error():.3f} px")
        return 0 if res.num_registered == res.num_images else 1
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
