#!/usr/bin/env python
"""Where the coupled first-order test runs (issue 10/11), measured side by side in one run (not a test).

Variants (engine switches through ``_ablation``; every setting is sound, only the work changes):

* ``default``: the coupled test on kept cubes of half-side ≤ max(1e-2, min(√(4/3·level), cap)) with cap 0.035
  below levels of 1e-2 rad (0.05 above), its LP on the first 8 correspondences first, and switched off at a
  depth above 1e-2 where it prunes < 60 % of the cubes it runs on (``relpose/staged.rs``: ``CoupledUsage``);
* ``before``: the previous rule — half-side ≤ 1e-2 below levels of 1e-2 rad, no prefix LP;
* ``prefix only``: the previous half-side rule with the prefix LP.

Problems: every verified pair (≥ 15 inliers) of the three shared real projects, with the CLI's settings
(τ = 4 px at the pair's focal length, region factor 1.5, stop at a witness); and the hard-geometry families of
``benchmarks/hard_geometry.py`` (N = 15, 100, seed 0, region stage off, 1 % gap, 10 s) plus the problems of
``benchmarks/relpose.py --quick`` (region 1.5). One engine thread, CPU time of this process (robust to other load
on the machine), variants interleaved per problem.

Usage:  python benchmarks/coupled_depth.py [--real-only | --synthetic-only]
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SHARED = HERE.parents[0].parent / "shared"

VARIANTS = {
    "default": {},
    "before": {"coupled_prefix": 0, "coupled_half_cap": 0.0},
    "prefix only": {"coupled_half_cap": 0.0},
}


def real_problems():
    """(set name, label, kwargs of certify_relative_pose) for every verified pair of the shared projects."""
    from certinit.colmap.reader import BearingCache, pair_correspondences, read_project
    from certinit.colmap.pairs import select_pairs
    from certinit.runner.pair import pair_focal_px
    from certinit.relative_pose import ransac_relative_pose

    work = tempfile.mkdtemp(prefix="certinit-coupled-")
    subprocess.run(["tar", "xJf", str(SHARED / "data" / "real-projects.tar.xz"), "-C", work], check=True)
    for name in ("kermit", "bundler_et", "sacre_coeur"):
        project = read_project(str(Path(work) / name / "database.db"), check=False)
        cache = BearingCache(project)
        for pid in select_pairs(project, min_inliers=15).pair_ids:
            pc = pair_correspondences(project, pid, cache)
            f = pair_focal_px(project, pc.image_id1, pc.image_id2)
            init = ransac_relative_pose(pc.rays1, pc.rays2, math.atan2(4.0, f), refine=True)
            yield name, f"{pc.name1} {pc.name2}", dict(
                rays1=pc.rays1, rays2=pc.rays2, initial_pose=init, max_error_rad=math.atan2(4.0, f),
                region_factor=1.5, stop_if_ambiguous=True, gap_abs=1e-6, time_limit_s=60.0)


def synthetic_problems():
    sys.path.insert(0, str(HERE))
    from hard_geometry import F_PX, FAMILIES  # benchmarks/hard_geometry.py
    from relpose import problems  # benchmarks/relpose.py

    from certinit.synthetic import make_problem

    for fam, (kind, kw) in FAMILIES.items():
        for n in (15, 100):
            p = make_problem(kind, n, seed=0, focal_px=F_PX, noise_px=0.5, **kw)
            yield "hard families", f"{fam} N={n}", dict(rays1=p.rays1, rays2=p.rays2, region_factor=0.0,
                                                         time_limit_s=10.0)
    for name, p in problems(True):
        yield "relpose.py --quick", name, dict(rays1=p.rays1, rays2=p.rays2, region_factor=1.5, time_limit_s=30.0)


def main() -> None:
    import certinit

    ap = argparse.ArgumentParser()
    ap.add_argument("--real-only", action="store_true")
    ap.add_argument("--synthetic-only", action="store_true")
    a = ap.parse_args()
    sources = []
    if not a.synthetic_only:
        sources.append(real_problems())
    if not a.real_only:
        sources.append(synthetic_problems())
    w = np.random.default_rng(0).normal(size=(20, 3))
    certinit.certify_relative_pose(w, w + 0.01, threads=1)  # warm-up, not reported
    totals: dict = defaultdict(lambda: [0.0, 0, 0, 0])  # (set, variant) -> seconds, cubes, problems, at a limit
    worst: dict = defaultdict(lambda: (0.0, ""))  # set -> largest default/before ratio
    statuses_differ = []
    for source in sources:
        for set_name, label, kw in source:
            seen = {}
            for vname, abl in VARIANTS.items():
                t0 = time.process_time()
                c = certinit.certify_relative_pose(gap_tol=0.01, threads=1, _ablation=abl, **kw)
                dt = time.process_time() - t0
                tot = totals[(set_name, vname)]
                tot[0] += dt
                tot[1] += c.stats.cubes_tested
                tot[2] += 1
                tot[3] += int(c.status.is_limit)
                seen[vname] = (dt, c.status.value)
            if seen["default"][1] != seen["before"][1]:
                statuses_differ.append((set_name, label, seen["before"][1], seen["default"][1]))
            ratio = seen["default"][0] / max(seen["before"][0], 1e-9)
            if seen["before"][0] > 0.05 and ratio > worst[set_name][0]:
                worst[set_name] = (ratio, label)
            print(f"{set_name:20s} {label:58s} " + "  ".join(f"{v}: {s[0]:6.2f}s {s[1]}" for v, s in seen.items()),
                  flush=True)
    print()
    print(f"{'problems':20s} {'variant':12s} {'n':>4s} {'CPU s':>8s} {'vs before':>9s} {'cubes':>10s} {'at limit':>8s}")
    for (set_name, vname), (sec, cubes, n, lim) in totals.items():
        base = totals[(set_name, "before")][0]
        print(f"{set_name:20s} {vname:12s} {n:4d} {sec:8.2f} {sec / base:9.2f} {cubes:10d} {lim:8d}")
    for set_name, (ratio, label) in worst.items():
        print(f"{set_name}: largest default/before time ratio {ratio:.2f} ({label}; problems ≥ 0.05 s)")
    print(f"statuses that differ between default and before: {statuses_differ or 'none'}")


if __name__ == "__main__":
    main()
