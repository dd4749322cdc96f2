#!/usr/bin/env python
"""certinit on real COLMAP projects against COLMAP's own two-view estimation, in one run (not a test).

Projects: the three of ``../shared/data/real-projects.tar.xz`` (unpacked into a temporary directory) and any
project folder given with ``--project DIR`` (a folder with ``database.db``, e.g. one made by
``../shared/tools/build_real.py``). Each database is copied and certified with the CLI's defaults
(``certify_project``: τ = 4 px, region factor 1.5, thresholds 2° / 10°, on to the gap past a witness, the extent
stage with its budgets, 2 workers, dry run; ``--modes default,decide-only`` adds the fast path beside it, run on
the same copy of the database one after the other).
COLMAP's ``estimate_calibrated_two_view_geometry`` then runs on the same verified inlier matches (keypoints in
pixels, the database's cameras, default options with compute_relative_pose, one thread), and the ratio of the two
wall times is printed. Statuses are counted; a pair "at a limit" is one that ended without a decision.

``--per-cube`` adds the cost per cube test of the large real pairs (≥ 900 inliers) against generated pairs of the
same size, both optimised to a 1 % gap with the region stage off, side by side.

Per project and mode: the statuses, the consistent pairs (not INCONSISTENT, SKIPPED or FAILED) whose lower bound is
> 0 (``LB>0``), whose region's extents are both bounded (``bnd``: not the 180° "not bounded"), whose extents are each
bounded or proven to reach past its cap (``b+c``: "≥ 30°" is a number too) and whose extent stage ended within its
tolerance or capped (``cmpl``).

Usage:  python benchmarks/real_projects.py [--project DIR ...] [--fountain] [--modes default,decide-only]
        [--time-limit 60] [--per-cube] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"


def colmap_seconds(db: str, pair_ids) -> float:
    """COLMAP's estimate_calibrated_two_view_geometry on the pairs' verified inliers, one after the other (the
    same measurement as benchmarks/project.py)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from project import colmap_time  # benchmarks/project.py

    return colmap_time(db, pair_ids)


def certify(db: str, args, mode: str = "default") -> dict:
    from certinit.bounds_view import extent_bounded
    from certinit.runner.pair import CertifySettings
    from certinit.runner.project import certify_project
    extra = {"stop_if_ambiguous": True, "bound_extents": False} if mode == "decide-only" else {}
    t0 = time.perf_counter()
    res = certify_project(db, settings=CertifySettings(time_limit_s=args.time_limit, **extra), workers=args.workers,
                          dry_run=True, log_every_s=math.inf)
    wall = time.perf_counter() - t0
    statuses = Counter(r.status for r in res.results)
    consistent = [r for r in res.results if r.status not in ("INCONSISTENT", "SKIPPED", "FAILED")]
    written = sum(1 for r in res.results if r.geometry_decision(res.settings)[0])
    slowest = max(res.results, key=lambda r: r.seconds, default=None)
    return {"wall_s": wall, "pairs": len(res.results), "statuses": dict(statuses), "would_write": written,
            "mode": mode, "consistent": len(consistent),
            "lb_positive": sum(1 for r in consistent if (r.lower_bound_rad or 0.0) > 0.0),
            "extents_bounded": sum(1 for r in consistent if extent_bounded(r.rotation_extent_deg)
                                   and extent_bounded(r.translation_extent_deg)),
            "extents_bounded_or_capped": sum(
                1 for r in consistent if (extent_bounded(r.rotation_extent_deg) or r.rotation_extent_capped)
                and (extent_bounded(r.translation_extent_deg) or r.translation_extent_capped)),
            "extents_complete": sum(1 for r in consistent if r.extents_complete),
            "pair_ids": [r.pair_id for r in res.results if r.status != "SKIPPED"],
            "slowest": None if slowest is None else {"pair": f"{slowest.name1} {slowest.name2}",
                                                     "status": slowest.status, "seconds": slowest.seconds,
                                                     "inliers": slowest.num_used}}


def per_cube(projects, args) -> list:
    """µs per cube test: large real pairs vs generated pairs of the same N (region off, 1 % gap)."""
    import certinit
    from certinit.colmap.reader import BearingCache, pair_correspondences, read_project
    from certinit.synthetic import perspective_pair
    rows = []
    for name, db in projects:
        p = read_project(db)
        cache = BearingCache(p)
        big = sorted((pid for pid, g in p.geometries.items() if g.num_inliers >= 900),
                     key=lambda pid: -p.geometries[pid].num_inliers)[:3]
        for pid in big:
            pc = pair_correspondences(p, pid, cache)
            real = certinit.certify_relative_pose(pc.rays1, pc.rays2, region_factor=0, time_limit_s=args.time_limit,
                                                  threads=1)
            syn = perspective_pair(pc.num_used, seed=1, noise_px=0.5)
            gen = certinit.certify_relative_pose(syn.rays1, syn.rays2, region_factor=0,
                                                 time_limit_s=args.time_limit, threads=1)
            us = [1e6 * c.stats.search_seconds / max(c.stats.cubes_tested, 1) for c in (real, gen)]
            rows.append({"project": name, "pair": f"{pc.name1} {pc.name2}", "N": pc.num_used,
                         "real_us_per_cube": us[0], "generated_us_per_cube": us[1], "ratio": us[0] / us[1],
                         "real_cubes": real.stats.cubes_tested, "generated_cubes": gen.stats.cubes_tested,
                         "real_status": real.status.name})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--project", action="append", default=[], help="extra project folder (with database.db)")
    ap.add_argument("--no-shared", action="store_true", help="skip the three shared projects")
    ap.add_argument("--fountain", action="store_true", help="also strecha_fountain_p11 (gt-projects.tar.xz)")
    ap.add_argument("--modes", default="default", help="comma-separated: default, decide-only")
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--per-cube", action="store_true")
    ap.add_argument("--json", help="write the results as JSON")
    args = ap.parse_args()

    work = tempfile.mkdtemp(prefix="certinit-real-")
    projects = []
    if not args.no_shared:
        subprocess.run(["tar", "xJf", str(SHARED / "data" / "real-projects.tar.xz"), "-C", work], check=True)
        projects += [(n, os.path.join(work, n, "database.db")) for n in ("kermit", "bundler_et", "sacre_coeur")]
    if args.fountain:
        subprocess.run(["tar", "xJf", str(SHARED / "data" / "gt-projects.tar.xz"), "-C", work], check=True)
        projects.append(("fountain", os.path.join(work, "strecha_fountain_p11", "database.db")))
    for d in args.project:
        dst = os.path.join(work, Path(d).name + "-extra.db")
        shutil.copy(os.path.join(d, "database.db"), dst)
        projects.append((Path(d).name, dst))

    out = {"projects": [], "per_cube": []}
    hdr = (f"{'project':<22}{'mode':<12}{'pairs':>6}{'OPT':>5}{'AMB':>5}{'INC':>5}{'lim':>5}{'skip':>5}"
           f"{'write':>6}{'LB>0':>6}{'bnd':>5}{'b+c':>5}{'cmpl':>5}{'certinit s':>11}{'COLMAP s':>10}{'ratio':>7}"
           "  slowest pair")
    print(hdr)
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    for name, db in projects:
        colmap = None
        for mode in modes:
            r = certify(db, args, mode)
            colmap = colmap_seconds(db, r["pair_ids"]) if colmap is None else colmap
            r["colmap_s"] = colmap
            r["ratio"] = r["wall_s"] / r["colmap_s"] if r["colmap_s"] > 0 else float("nan")
            st = r["statuses"]
            limits = sum(v for k, v in st.items() if k in ("TIME_LIMIT", "CUBE_LIMIT", "RESOLUTION_LIMIT", "FAILED"))
            sl = r["slowest"] or {}
            print(f"{name:<22}{mode:<12}{r['pairs']:>6}{st.get('OPTIMAL', 0):>5}{st.get('AMBIGUOUS', 0):>5}"
                  f"{st.get('INCONSISTENT', 0):>5}{limits:>5}{st.get('SKIPPED', 0):>5}{r['would_write']:>6}"
                  f"{r['lb_positive']:>6}{r['extents_bounded']:>5}{r['extents_bounded_or_capped']:>5}{r['extents_complete']:>5}"
                  f"{r['wall_s']:>11.2f}{r['colmap_s']:>10.2f}{r['ratio']:>7.1f}  "
                  f"{sl.get('pair', '')} ({sl.get('status', '')}, {sl.get('inliers', 0)} inl., "
                  f"{sl.get('seconds', 0):.2f} s)",
                  flush=True)
            del r["pair_ids"]
            out["projects"].append({"project": name, **r})
    if args.per_cube:
        print(f"\n{'project':<14}{'pair':<34}{'N':>6}{'real µs/cube':>14}{'gen. µs/cube':>14}{'ratio':>7}"
              f"{'real cubes':>12}{'gen. cubes':>12}")
        for row in per_cube(projects, args):
            print(f"{row['project']:<14}{row['pair']:<34}{row['N']:>6}{row['real_us_per_cube']:>14.1f}"
                  f"{row['generated_us_per_cube']:>14.1f}{row['ratio']:>7.2f}{row['real_cubes']:>12}"
                  f"{row['generated_cubes']:>12}", flush=True)
            out["per_cube"].append(row)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=2)
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
