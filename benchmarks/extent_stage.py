#!/usr/bin/env python
"""The extent stage (docs/method.md §8.6) on real COLMAP projects: certify with and without it, side by side in one
run (not a test).

Projects: the three of ``../shared/data/real-projects.tar.xz`` and the fountain of ``gt-projects.tar.xz``
(unpacked into a temporary directory), or the folders given with ``--project DIR``. Each database is copied and
certified twice with the CLI's defaults (``certify_project``, 2 workers, dry run, no refinement: it is the same in
both), once plain and once with ``bound_extents=True``; the wall times and their ratio are printed, then, for the
pairs whose extent stage ran, how many ended within the tolerance (``complete``), how many reached a cap, and the
median proven / achieved extents.

With ``--dump DIR`` nothing is certified: every pair (≥ 15 used correspondences) of the projects is written to
``DIR/<project>-<pair id>.txt`` as the input of the engine's per-depth trace of the stage
(``cargo run --release --example extent_trace -- FILE``, engine/examples/extent_trace.rs): the pair's focal length,
the RANSAC start rotation ``certify`` uses (or ``none``), then the unit rays, one correspondence a line.

Usage:  python benchmarks/extent_stage.py [--project DIR ...] [--time-limit 60] [--json FILE] [--dump DIR]
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import statistics
import tarfile
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"


def run(db: str, extents: bool, time_limit: float) -> dict:
    from certinit import CertifySettings, certify_project

    settings = CertifySettings(time_limit_s=time_limit, bound_extents=extents, refine=False)
    t0 = time.perf_counter()
    res = certify_project(db, settings=settings, workers=2, dry_run=True, log_every_s=math.inf)
    wall = time.perf_counter() - t0
    rows = [r for r in res.results if r.extents_complete is not None]
    return {
        "wall_s": wall,
        "statuses": dict(Counter(r.status for r in res.results)),
        "staged": len(rows),
        "complete": sum(1 for r in rows if r.extents_complete),
        "capped": sum(1 for r in rows if r.rotation_extent_capped or r.translation_extent_capped),
        "pairs": [{"pair": f"{r.name1} {r.name2}", "status": r.status, "seconds": r.seconds,
                   "rotation_deg": r.rotation_extent_deg, "rotation_achieved_deg": r.rotation_extent_achieved_deg,
                   "translation_deg": r.translation_extent_deg,
                   "translation_achieved_deg": r.translation_extent_achieved_deg,
                   "capped": [r.rotation_extent_capped, r.translation_extent_capped],
                   "complete": r.extents_complete} for r in rows],
    }


def dump(projects: list[Path], out: Path) -> None:
    """Each pair's focal length, RANSAC start and rays, as engine/examples/extent_trace.rs reads them."""
    from certinit.colmap.reader import BearingCache, pair_correspondences, read_project
    from certinit.relative_pose import ransac_relative_pose
    from certinit.runner.pair import CertifySettings, pair_focal_px

    settings = CertifySettings()
    out.mkdir(parents=True, exist_ok=True)
    for proj in projects:
        p = read_project(str(proj / "database.db"))
        cache = BearingCache(p)
        for pid in sorted(p.geometries):
            pc = pair_correspondences(p, pid, cache)
            if pc.error is not None or pc.num_used < 15:
                continue
            f = pair_focal_px(p, pc.image_id1, pc.image_id2)
            init = ransac_relative_pose(pc.rays1, pc.rays2, math.atan2(settings.ransac_max_error_px, f))
            start = "none" if init is None else " ".join(f"{x:.17g}" for x in init.rotation.matrix().ravel())
            lines = [f"{f:.17g}", start] + [" ".join(f"{x:.17g}" for x in (*a, *b))
                                            for a, b in zip(pc.rays1, pc.rays2)]
            (out / f"{proj.name}-{pid}.txt").write_text("\n".join(lines) + "\n")


def median(xs) -> float:
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return statistics.median(xs) if xs else math.nan


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--project", action="append", default=[], help="project folder (with database.db)")
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--json", help="write the results as JSON")
    ap.add_argument("--dump", help="write each pair's input of engine/examples/extent_trace.rs here, certify nothing")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="certinit-extents-"))
    projects = [Path(p) for p in args.project]
    if not projects:
        for archive in ("real-projects.tar.xz", "gt-projects.tar.xz"):
            with tarfile.open(SHARED / "data" / archive) as tf:
                tf.extractall(tmp / "src", filter="data")
        projects = sorted(p.parent for p in (tmp / "src").glob("*/database.db"))
    if args.dump:
        dump(projects, Path(args.dump))
        shutil.rmtree(tmp, ignore_errors=True)
        return
    out = {}
    print(f"{'project':22} {'pairs':>5} {'plain s':>8} {'extents s':>9} {'ratio':>6} {'staged':>6} {'complete':>8} "
          f"{'capped':>6}  median rotation proven/achieved, baseline proven/achieved (deg, complete pairs)")
    for proj in projects:
        res = {}
        for extents in (False, True):
            db = tmp / f"{proj.name}-{int(extents)}.db"
            shutil.copy(proj / "database.db", db)
            res[extents] = run(str(db), extents, args.time_limit)
        e = res[True]
        done = [p for p in e["pairs"] if p["complete"]]
        print(f"{proj.name:22} {sum(e['statuses'].values()):5d} {res[False]['wall_s']:8.1f} {e['wall_s']:9.1f} "
              f"{e['wall_s'] / res[False]['wall_s']:6.1f} {e['staged']:6d} {e['complete']:8d} {e['capped']:6d}  "
              f"{median(p['rotation_deg'] for p in done):.2f}/{median(p['rotation_achieved_deg'] for p in done):.2f}, "
              f"{median(p['translation_deg'] for p in done):.2f}/"
              f"{median(p['translation_achieved_deg'] for p in done):.2f}", flush=True)
        out[proj.name] = {"plain": res[False], "extents": e}
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
