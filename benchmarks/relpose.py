"""Relative-pose benchmark: default mode vs paper mode vs pycolmap RANSAC + refinement, side by side.

Not a test. Prints one table per run (time, cubes, UB, LB, gap in radians and pixels at f = 800 px) and the
paper/default time ratio measured in the same run, then the per-phase statistics of one problem. Times are the
median of --repeats runs (3) for runs under a second, after one warm-up call.

    python benchmarks/relpose.py                 # full set
    python benchmarks/relpose.py --quick         # smaller set
    python benchmarks/relpose.py --only 360      # problems whose name contains "360"
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import statistics
import time
from types import SimpleNamespace

import numpy as np
import pycolmap

import certinit
from certinit.synthetic import make_problem

F_PX = 800.0
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def problems(quick: bool):
    out = []
    for n in (29, 100, 794) + (() if quick else (6572,)):
        out.append((f"60deg sideways N={n}",
                    make_problem("sideways", n, seed=0, fov_deg=60, focal_px=F_PX, noise_px=0.5)))
    for n in (100, 1000):
        out.append((f"360deg N={n}", make_problem("360", n, seed=0, noise_rad=0.5 / F_PX)))
    seeds = (0, 1) if quick else (0, 1, 2)
    for s in seeds:
        out.append((f"weak 40deg N=16 s{s}",
                    make_problem("sideways", 16, seed=s, fov_deg=40, focal_px=F_PX, noise_px=0.5)))
    for s in seeds:
        out.append((f"weak 60deg N=20 s{s}",
                    make_problem("sideways", 20, seed=s, fov_deg=60, focal_px=F_PX, noise_px=0.5)))
    if not quick:
        # A generated-project pair with a large L∞ optimum (~0.0125 rad), tests/data/large_error_pair.txt.
        d = np.loadtxt(os.path.join(ROOT, "tests", "data", "large_error_pair.txt"))
        out.append(("large-error pair N=143", SimpleNamespace(rays1=d[:, :3], rays2=d[:, 3:])))
    return out


def pycolmap_baseline(p):
    opts = pycolmap.RANSACOptions()
    opts.max_error = 4.0 / F_PX
    opts.random_seed = 0
    t0 = time.perf_counter()
    est = pycolmap.estimate_relative_pose(p.rays1, p.rays2, opts)
    if est is None:
        return time.perf_counter() - t0, float("nan")
    pose = est["cam2_from_cam1"]
    try:
        pose = pycolmap.refine_relative_pose(pose, p.rays1, p.rays2, est["inlier_mask"])["cam2_from_cam1"]
    except Exception:
        pass
    dt = time.perf_counter() - t0
    rot = pose.rotation.matrix()
    c = -rot.T @ pose.translation
    c = c / np.linalg.norm(c)
    err = float(np.max(certinit._core.exact_errors(rot, c, p.rays1, p.rays2)))
    return dt, err


def timed(run, repeats: int):
    """Median wall time of `run()` over `repeats` calls (one call when the first takes over a second), and the
    last result."""
    ts = []
    out = None
    for _ in range(max(repeats, 1)):
        t0 = time.perf_counter()
        out = run()
        ts.append(time.perf_counter() - t0)
        if ts[0] > 1.0:
            break
    return statistics.median(ts), out


def px(a: float) -> float:
    return math.tan(a) * F_PX


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", default="")
    ap.add_argument("--time-limit", type=float, default=30.0)
    ap.add_argument("--gap", type=float, default=0.01)
    ap.add_argument("--out", default="")
    ap.add_argument("--repeats", type=int, default=3, help="median of this many runs for runs under 1 s")
    a = ap.parse_args()
    # Warm-up (thread pool, first-call costs), not reported.
    w = make_problem("sideways", 29, seed=1, fov_deg=60, focal_px=F_PX, noise_px=0.5)
    certinit.certify_relative_pose(w.rays1, w.rays2)
    head = (f"{'problem':24s} {'mode':9s} {'time s':>8s} {'cubes':>9s} {'UB rad':>10s} {'LB rad':>10s} "
            f"{'gap %':>6s} {'UB px':>7s} {'gap px':>8s} {'status':>11s}")
    lines = [head]
    print(head, flush=True)
    ratios = []
    for name, p in problems(a.quick):
        if a.only and a.only not in name:
            continue
        times = {}
        # "default" is the API's default (certified region at 1.5 × UB, then the gap); "no-region" the same search
        # without the region stage (region_factor=0); "paper" Hartley & Kahl as published (region off too).
        for mode, kw in (("default", {}), ("no-region", {"region_factor": 0.0}),
                         ("paper", {"mode": "paper", "region_factor": 0.0})):
            run = functools.partial(certinit.certify_relative_pose, p.rays1, p.rays2, gap_tol=a.gap,
                                    time_limit_s=a.time_limit, **kw)
            dt, c = timed(run, a.repeats)
            times[mode] = dt
            line = (f"{name:24s} {mode:9s} {dt:8.3f} {c.stats.cubes_tested:9d} {c.upper_bound_rad:10.3e} "
                    f"{c.lower_bound_rad:10.3e} {100 * c.relative_gap:6.2f} {px(c.upper_bound_rad):7.3f} "
                    f"{c.gap_px(F_PX):8.4f} {c.status.value:>11s}")
            print(line, flush=True)
            lines.append(line)
        runs = [pycolmap_baseline(p) for _ in range(max(a.repeats, 1))]
        dt, err = statistics.median(r[0] for r in runs), runs[-1][1]
        line = f"{name:24s} {'pycolmap':9s} {dt:8.3f} {'-':>9s} {err:10.3e} {'-':>10s} {'-':>6s} {px(err):7.3f}"
        print(line, flush=True)
        lines.append(line)
        ratios.append((name, times["paper"] / times["default"], times["default"] / times["no-region"],
                       times["default"] / max(dt, 1e-9)))
    lines.append("")
    lines.append(f"{'problem':24s} {'paper/default time':>20s} {'default/no-region':>18s} "
                 f"{'default/pycolmap time':>22s}")
    for name, r, rr, rc in ratios:
        lines.append(f"{name:24s} {r:20.2f} {rr:18.2f} {rc:22.1f}")
    print("\n".join(lines[-len(ratios) - 1:]))
    # Where the time goes, for one representative problem.
    p = make_problem("sideways", 100, seed=0, fov_deg=60, focal_px=F_PX, noise_px=0.5)
    c = certinit.certify_relative_pose(p.rays1, p.rays2, gap_tol=a.gap, time_limit_s=a.time_limit)
    lines.append("")
    lines.append("per phase, 60deg sideways N=100 (default mode):")
    lines.append(f"{'depth':>5s} {'half-side':>10s} {'tested':>8s} {'strip':>7s} {'LP':>7s} {'coupled':>7s} "
                 f"{'survived':>8s} {'us/cube':>8s} {'corr/pruned':>11s} {'corr/surv':>9s}")
    for ph in c.stats.phases:
        pruned = ph.tested - ph.survived
        lines.append(f"{ph.depth:5d} {ph.half_side_rad:10.2e} {ph.tested:8d} {ph.pruned_strip:7d} {ph.pruned_lp:7d} "
                     f"{ph.pruned_coupled:7d} {ph.survived:8d} {1e6 * ph.seconds / max(ph.tested, 1):8.2f} "
                     f"{ph.examined_pruned / max(pruned, 1):11.1f} {ph.examined_feasible / max(ph.survived, 1):9.1f}")
    lines.append(f"share of pruned cubes pruned by the strip test alone: {100 * c.stats.pruned_by_strip_share:.1f} %; "
                 f"initial upper bound {1e3 * c.stats.initial_seconds:.1f} ms")
    print("\n".join(lines[-len(c.stats.phases) - 4:]))
    if a.out:
        with open(a.out, "w") as fh:
            fh.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
