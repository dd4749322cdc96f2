#!/usr/bin/env python
"""Incremental reconstruction: COLMAP's default initialisation vs certinit's certified initial pair.

Not a test. Generated projects with ground truth (sample_data/make_sample.py: distorted SIMPLE_RADIAL /
OPENCV / PINHOLE cameras, 0.5 px noise, outlier matches, COLMAP's own geometric verification):

* ``plain``: the project as generated;
* ``moving object``: the same, plus a rigid moving object seen only by the pair with the most inliers
  (tests/reconstruct_helpers.py: its matches are appended to the pair's verified inliers and outnumber the
  true ones), the case where COLMAP's inlier-count heuristic picks a pair whose majority motion is wrong.

For each: registered images, models, mean reprojection error, pose error against the generator's truth
(gauge-free, over every pair of registered images: max and median relative-rotation error, median
translation-direction error) and wall time, both with ``multiple_models`` on (COLMAP's default) and off.

A second table (``--sweep N``, default 10) repeats the moving-object construction on small 8-image
projects (tests/reconstruct_helpers.synth_project, seeds 0..N-1, 150 and 200 points) with
``multiple_models = False`` and counts how often each initialisation ends with all 8 images.

Usage: python benchmarks/reconstruct.py [--rigs 3 --frames 10 --seed 7 --candidates 10 --sweep 10 --out FILE]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "sample_data"))
sys.path.insert(0, os.path.join(ROOT, "tests"))

from make_sample import make_project  # noqa: E402
from reconstruct_helpers import add_moving_object, gt_relative_pose, most_matched_pair, synth_project  # noqa: E402


def pose_stats(rec, gt):
    from certinit.reconstruct import pose_difference_deg
    ids = sorted(int(i) for i in rec.reg_image_ids())
    rot, tr = [], []
    for a in range(len(ids)):
        for b in range(a + 1, len(ids)):
            est = rec.images[ids[b]].cam_from_world() * rec.images[ids[a]].cam_from_world().inverse()
            r, t = pose_difference_deg(est, gt_relative_pose(gt, ids[a], ids[b]))
            rot.append(r)
            tr.append(t)
    if not rot:
        return float("nan"), float("nan"), float("nan")
    return float(np.max(rot)), float(np.median(rot)), float(np.median(tr))


def colmap_initial_pair(db, opts, gt):
    """COLMAP's own first choice of initial pair (IncrementalMapper.find_initial_image_pair): ids and the
    rotation error (degrees) of its re-estimated pose against the truth."""
    import pycolmap
    from certinit.reconstruct import pose_difference_deg
    with pycolmap.Database.open(db) as d:
        cache = pycolmap.DatabaseCache.create(d, pycolmap.DatabaseCacheOptions(min_num_matches=15))
    m = pycolmap.IncrementalMapper(cache)
    m.begin_reconstruction(pycolmap.Reconstruction())
    r = m.find_initial_image_pair(opts.get_mapper(), -1, -1)
    if r is None:
        return "none", float("nan")
    (i, j), pose = r
    return f"{min(i, j)}-{max(i, j)}", pose_difference_deg(pose, gt_relative_pose(gt, i, j))[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rigs", type=int, default=3)
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--candidates", type=int, default=10)
    ap.add_argument("--sweep", type=int, default=10)
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    import pycolmap
    from certinit.runner.pair import CertifySettings
    from certinit.reconstruct import pose_difference_deg, reconstruct

    pycolmap.logging.minloglevel = 2
    settings = CertifySettings(gap_tol=0.05, time_limit_s=30.0)
    work = tempfile.mkdtemp(prefix="certinit-bench-rec-")
    lines = []
    rejected = set()

    def out(s=""):
        print(s, flush=True)
        lines.append(s)

    try:
        base = os.path.join(work, "plain")
        db0 = make_project(base, rigs=a.rigs, frames=a.frames, seed=a.seed, write_gt=True)
        gt = pycolmap.Reconstruction(os.path.join(base, "gt"))
        mov = os.path.join(work, "moving")
        os.makedirs(mov)
        db1 = os.path.join(mov, "database.db")
        shutil.copyfile(db0, db1)
        i1, i2, n = most_matched_pair(db1)
        k = add_moving_object(db1, i1, i2, n=int(1.5 * n), seed=1)
        images = os.path.join(work, "images")
        os.makedirs(images)
        n_img = len(gt.images)
        out(f"project: make_sample.py --rigs {a.rigs} --frames {a.frames} --seed {a.seed} ({n_img} images); "
            f"moving object: {k} matches added to pair {i1}-{i2} ({n} true inliers); "
            f"certified init: {a.candidates} candidates, gap 5 %, 30 s limit")
        out()
        out(f"{'project':<14} {'multi':<5} {'init':<9} {'pair':>7} {'reg':>6} {'models':>6} {'reproj px':>9} "
            f"{'init err':>8} {'rot max':>8} {'rot med':>8} {'t med':>7} {'choose s':>8} {'total s':>8}")
        for label, db in (("plain", db0), ("moving object", db1)):
            for multi in (True, False):
                for init in ("colmap", "certified"):
                    opts = pycolmap.IncrementalPipelineOptions()
                    opts.extract_colors = False
                    opts.random_seed = 0
                    opts.multiple_models = multi
                    o = os.path.join(work, f"out-{label[:3]}-{multi}-{init}")
                    t = time.perf_counter()
                    res = reconstruct(db, images, o, options=opts, init=init, settings=settings,
                                      choose_options={"candidates": a.candidates})
                    wall = time.perf_counter() - t
                    best = res.best
                    if best is None:
                        out(f"{label:<14} {str(multi):<5} {init:<9} {'-':>7} {0:>3}/{n_img:<2} {0:>6}")
                        continue
                    rmax, rmed, tmed = pose_stats(best, gt)
                    if res.choice is not None:
                        c = res.choice.pair
                        pair = f"{c.image_id1}-{c.image_id2}"
                        ierr = pose_difference_deg(c.cam2_from_cam1, gt_relative_pose(gt, c.image_id1,
                                                                                       c.image_id2))[0]
                        for r in res.choice.rejected:
                            rejected.add(f"{label}: {r.image_id1}-{r.image_id2} {r.rejected}")
                    else:
                        pair, ierr = colmap_initial_pair(db, opts, gt)
                    out(f"{label:<14} {str(multi):<5} {init:<9} {pair:>7} {res.num_registered:>3}/{n_img:<2} "
                        f"{len(res.reconstructions):>6} {best.compute_mean_reprojection_error():>9.3f} {ierr:>8.3f} "
                        f"{rmax:>8.3f} {rmed:>8.3f} {tmed:>7.3f} {res.timings.get('choose', 0.0):>8.1f} "
                        f"{wall:>8.1f}")
        out()
        for r in sorted(rejected):
            out(f"certified chooser rejected {r}")
        out("reg = images in the largest model; rot/t = relative-pose errors (degrees) vs the generator's truth "
            "over all pairs of that model's images; init err = rotation error (degrees) of the initial pair's "
            "two-view pose (COLMAP: find_initial_image_pair's RANSAC pose; certified: the certificate's); "
            "choose s = certifying candidates + ranking.")
        if a.sweep:
            out()
            out(f"moving-object sweep: 8-image projects, seeds 0..{a.sweep - 1} x 150/200 points, "
                f"multiple_models = False, 4 candidates")
            out(f"{'init':<10} {'all 8 registered':>16} {'wrong 2-image model':>19} {'max rot err (ok runs)':>21} "
                f"{'mean s':>7}")
            stats = {"colmap": [], "certified": []}
            for seed in range(a.sweep):
                for pts in (150, 200):
                    d = os.path.join(work, f"sweep-{seed}-{pts}")
                    db, sgt = synth_project(d, frames=8, points=pts, noise_px=0.5, seed=seed)
                    p1, p2, n = most_matched_pair(db)
                    add_moving_object(db, p1, p2, n=250, seed=1)
                    for init in ("colmap", "certified"):
                        opts = pycolmap.IncrementalPipelineOptions()
                        opts.extract_colors = False
                        opts.random_seed = 0
                        opts.multiple_models = False
                        t = time.perf_counter()
                        try:
                            res = reconstruct(db, images, os.path.join(d, f"out-{init}"), options=opts, init=init,
                                              settings=settings, choose_options={"candidates": 4})
                            reg = res.num_registered
                            err = pose_stats(res.best, sgt)[0] if res.best is not None else float("nan")
                        except Exception as e:  # a failed run counts as not reconstructed
                            print(f"  {init} seed {seed} {pts}: {e}")
                            reg, err = 0, float("nan")
                        stats[init].append((reg, err, time.perf_counter() - t))
                    shutil.rmtree(d, ignore_errors=True)
            for init, rows in stats.items():
                ok = [r for r in rows if r[0] == 8]
                two = sum(1 for r in rows if r[0] == 2)
                worst = max((r[1] for r in ok), default=float("nan"))
                out(f"{init:<10} {len(ok):>9}/{len(rows):<6} {two:>19} {worst:>21.3f} "
                    f"{np.mean([r[2] for r in rows]):>7.1f}")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if a.out:
        with open(a.out, "w", encoding="utf-8") as fh:
            fh.write("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
