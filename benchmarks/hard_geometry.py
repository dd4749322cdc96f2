"""Hard-geometry benchmark (issue 11): a forced 1 % gap on the families whose near-optimal rotations form long,
thin valleys — narrow fields of view, points clustered in part of the image, nearly collinear image points, tiny
baselines, planar scenes, 10 % outliers.

Not a test. For every family and N it runs the engine with the region stage off (``region_factor=0``: the
optimum itself, to the gap, as issue 11 measures it) and, with ``--modes``, other modes beside it in the same
run, and prints one line per problem and a summary per family: how many reached the gap within the time
limit, median and worst time, median cubes. Pixels at f = 800 px.

    python benchmarks/hard_geometry.py --quick                 # N = 15, 100; one seed
    python benchmarks/hard_geometry.py                         # N = 15, 50, 200, 1000; two seeds
    python benchmarks/hard_geometry.py --modes no-region,paper # paper mode beside it
    python benchmarks/hard_geometry.py --only fov20
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time
from typing import Any

import certinit
from certinit.synthetic import make_problem

F_PX = 800.0

# name -> (generator kind, keyword arguments of certinit.synthetic.perspective_pair)
FAMILIES: dict[str, tuple[str, dict[str, Any]]] = {
    "fov20": ("sideways", dict(fov_deg=20.0)),
    "fov24": ("sideways", dict(fov_deg=24.0)),
    "quarter": ("sideways", dict(fov_deg=60.0, patch=0.25)),
    "eighth": ("sideways", dict(fov_deg=60.0, patch=0.125)),
    "collinear": ("sideways", dict(fov_deg=60.0, line_width_px=3.0)),
    "tiny-baseline": ("sideways", dict(fov_deg=60.0, baseline=0.05)),
    "planar": ("planar", dict(fov_deg=60.0)),
    "outliers10": ("sideways", dict(fov_deg=60.0, outlier_ratio=0.1)),
}

MODES: dict[str, dict[str, Any]] = {
    "no-region": dict(region_factor=0.0),
    "default": dict(),
    # the coupled test only at half-sides ≤ 1e-2, whatever the level (the engine raises it at levels ≥ 1e-2 rad)
    "coupled-1e-2": dict(region_factor=0.0, _ablation={"coupled_level_scale": 0.0}),
    "paper": dict(mode="paper", region_factor=0.0),
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", default="", help="families whose name contains this")
    ap.add_argument("--modes", default="no-region", help="comma-separated, of: " + ", ".join(MODES))
    ap.add_argument("--sizes", default="", help="comma-separated N (default: 15,50,200,1000; 15,100 with --quick)")
    ap.add_argument("--time-limit", type=float, default=10.0)
    ap.add_argument("--gap", type=float, default=0.01)
    ap.add_argument("--seeds", type=int, default=0, help="seeds per (family, N); 0: 1 with --quick, else 2")
    a = ap.parse_args()
    sizes = tuple(int(x) for x in a.sizes.split(",")) if a.sizes else (15, 100) if a.quick else (15, 50, 200, 1000)
    seeds = range(a.seeds or (1 if a.quick else 2))
    modes = [m.strip() for m in a.modes.split(",") if m.strip()]
    w = make_problem("sideways", 29, seed=1, fov_deg=60, focal_px=F_PX, noise_px=0.5)
    certinit.certify_relative_pose(w.rays1, w.rays2)  # warm-up, not reported
    print(f"{'family':14s} {'N':>5s} {'seed':>4s} {'mode':9s} {'time s':>7s} {'cubes':>9s} {'UB px':>7s} "
          f"{'gap %':>6s} {'status':>11s}", flush=True)
    summary: dict[tuple[str, str], list[tuple[float, int, bool]]] = {}
    for fam, (kind, kw) in FAMILIES.items():
        if a.only and a.only not in fam:
            continue
        for n in sizes:
            for s in seeds:
                p = make_problem(kind, n, seed=s, focal_px=F_PX, noise_px=0.5, **kw)
                for mode in modes:
                    t0 = time.perf_counter()
                    c = certinit.certify_relative_pose(p.rays1, p.rays2, gap_tol=a.gap, time_limit_s=a.time_limit,
                                                       **MODES[mode])
                    dt = time.perf_counter() - t0
                    reached = c.status.value == "optimal"
                    summary.setdefault((fam, mode), []).append((dt, c.stats.cubes_tested, reached))
                    print(f"{fam:14s} {n:5d} {s:4d} {mode:9s} {dt:7.2f} {c.stats.cubes_tested:9d} "
                          f"{F_PX * c.upper_bound_rad:7.3f} {100 * c.relative_gap:6.2f} {c.status.value:>11s}",
                          flush=True)
    print()
    print(f"{'family':14s} {'mode':9s} {'reached':>8s} {'median s':>9s} {'max s':>7s} {'median cubes':>13s}")
    for (fam, mode), rows in summary.items():
        ok = sum(r[2] for r in rows)
        print(f"{fam:14s} {mode:9s} {ok:>3d}/{len(rows):<4d} {statistics.median(r[0] for r in rows):9.2f} "
              f"{max(r[0] for r in rows):7.2f} {int(statistics.median(r[1] for r in rows)):13d}")
    # Issue 11's targets read over all the families together (≥ 90 % reached, median ≤ 1 s), beside the families.
    for mode in modes:
        rows = [r for (_, m), rs in summary.items() if m == mode for r in rs]
        if rows:
            ok = sum(r[2] for r in rows)
            med = statistics.median(r[0] for r in rows)
            print(f"{'all families':14s} {mode:9s} {ok:>3d}/{len(rows):<4d} {med:9.2f} "
                  f"{max(r[0] for r in rows):7.2f} {int(statistics.median(r[1] for r in rows)):13d}"
                  f"   ({100 * ok / len(rows):.1f} % reached)")
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak resident memory of this process: {rss_mb:.0f} MB")


if __name__ == "__main__":
    main()
