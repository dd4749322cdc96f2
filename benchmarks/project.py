#!/usr/bin/env python
"""Pairs per second of certinit on whole COLMAP projects vs COLMAP's own
``estimate_calibrated_two_view_geometry`` on the same pairs (not a test).

Projects: sample_data/database.db and a generated project with >= 30 images
(sample_data/make_sample.py with more rigs/frames).  Each project is copied to a
temporary directory and certified with ``certify_project`` (dry run: nothing is
written, so the timing excludes nothing but the SQLite commit).  COLMAP's estimate
is run on the same verified inlier matches (keypoints in pixels, the cameras of the
database, default TwoViewGeometryOptions with compute_relative_pose=True), one
pair after the other in one thread.

Usage:  python benchmarks/project.py [--images 30] [--gap 0.01] [--time-limit 20] [--max-pairs N]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "sample_data"))


def colmap_time(db: str, pair_ids) -> float:
    import pycolmap
    from certinit.colmap.reader import image_ids_from_pair_id, read_project
    p = read_project(db)
    opts = pycolmap.TwoViewGeometryOptions()
    opts.compute_relative_pose = True
    opts.ransac.random_seed = 0
    t = 0.0
    for pid in pair_ids:
        i1, i2 = image_ids_from_pair_id(pid)
        m = p.geometries[pid].inlier_matches
        c1, c2 = p.camera_of(i1), p.camera_of(i2)
        k1, k2 = p.keypoints[i1], p.keypoints[i2]
        t0 = time.perf_counter()
        pycolmap.estimate_calibrated_two_view_geometry(c1, k1, c2, k2, m, opts)
        t += time.perf_counter() - t0
    return t


def run(name: str, db: str, args) -> dict:
    from certinit.colmap.pairs import select_pairs
    from certinit.colmap.reader import read_project
    from certinit.runner.pair import CertifySettings
    from certinit.runner.project import certify_project
    sel = select_pairs(read_project(db), min_inliers=15).pair_ids
    if args.max_pairs:
        sel = sel[: args.max_pairs]
    t0 = time.perf_counter()
    res = certify_project(db, settings=CertifySettings(gap_tol=args.gap, time_limit_s=args.time_limit),
                          pairs=[divmod(p, 2147483647) for p in sel], workers=args.workers, dry_run=True)
    t_cert = time.perf_counter() - t0
    t_col = colmap_time(db, sel)
    c = res.counts()
    n = len(res.results)
    out = dict(project=name, pairs=n, certinit_s=t_cert, certinit_pairs_per_s=n / t_cert,
               colmap_s=t_col, colmap_pairs_per_s=n / t_col if t_col else float("inf"),
               ratio=t_cert / t_col if t_col else float("inf"), **c,
               median_pair_s=float(np.median([r.seconds for r in res.results])) if n else 0.0)
    print(f"{name}: {n} pairs; certinit {t_cert:.2f} s ({out['certinit_pairs_per_s']:.3f} pairs/s, "
          f"{args.workers} workers, median {out['median_pair_s']:.2f} s/pair; certified {c['certified']}, "
          f"at a limit {c['gap_not_reached']}, failed {c['failed']}, skipped {c['skipped']}) | "
          f"COLMAP estimate_calibrated_two_view_geometry {t_col:.3f} s ({out['colmap_pairs_per_s']:.1f} pairs/s, "
          f"1 thread) | ratio certinit/COLMAP time = {out['ratio']:.0f}x", flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=30, help="images of the generated project (>= 30)")
    ap.add_argument("--gap", type=float, default=0.01)
    ap.add_argument("--time-limit", type=float, default=20.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--max-pairs", type=int, default=0, help="limit pairs per project (0 = all)")
    ap.add_argument("--skip-sample", action="store_true")
    a = ap.parse_args(argv)
    import logging
    import pycolmap
    pycolmap.logging.minloglevel = 2
    logging.basicConfig(level=logging.WARNING)
    from make_sample import make_project
    tmp = tempfile.mkdtemp(prefix="certinit_bench_")
    try:
        if not a.skip_sample:
            db = os.path.join(tmp, "sample.db")
            shutil.copyfile(ROOT / "sample_data" / "database.db", db)
            run("sample_data", db, a)
        rigs = 3
        frames = -(-a.images // rigs)
        big = make_project(os.path.join(tmp, "big"), rigs=rigs, frames=frames, points=150, seed=7,
                           write_gt=False)
        run(f"generated ({rigs * frames} images)", big, a)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
