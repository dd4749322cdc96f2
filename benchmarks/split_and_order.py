#!/usr/bin/env python
"""Would 2-way splits or a best-first order pay on the hard families (issue 11)? Two measurements, one run (not a
test).

1. **Split pattern.** The search is stopped at a coarse resolution (``resolution_rad``), so that its survivors are
   cubes of one size that the cube test kept at the 1 % gap level ε = 0.99·UB. For a sample of them, each of the
   8 children (half-side h) is tested at ε with ``_core.cube_feasible``, and so is, for every axis and side, a proxy
   of the half-box a 2-way split would make: the cube of half-side √3·h at the half-box's centre, whose rotation
   radius (3h) is the half-box's (half-sides h, 2h, 2h). The proxy is optimistic: it tests a cube of that radius,
   not the longer half-box. A 2-way split pays only if half-boxes are pruned often where their parent was kept
   (2 tests instead of 8); where nothing below the parent prunes, it costs 2 + 4 + 8 tests instead of 8.
2. **Order.** Every cube test runs at a fixed level (the gap level at the current upper bound), so any order tests
   the same cubes unless the upper bound improves during the search. Printed: the initial and final upper bounds
   of the same problems optimised to the gap with the region stage off (``benchmarks/hard_geometry.py``'s mode).

Usage:  python benchmarks/split_and_order.py [--n 50] [--seeds 2] [--sample 400] [--time-limit 10]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

import certinit
from certinit import _core
from certinit.synthetic import make_problem

F_PX = 800.0
FAMILIES = {
    "fov20": dict(fov_deg=20.0),
    "quarter": dict(fov_deg=60.0, patch=0.25),
    "eighth": dict(fov_deg=60.0, patch=0.125),
    "collinear": dict(fov_deg=60.0, line_width_px=3.0),
}
# Survivors of half-side π/256 (0.0123 rad): the search keeps, unsplit, the cubes whose children would be smaller
# than its resolution.
SURVIVOR_HALF = math.pi / 256


def split_pattern(p, sample: int, rng) -> dict:
    c = certinit.certify_relative_pose(p.rays1, p.rays2, gap_tol=0.01, region_factor=0.0,
                                       resolution_rad=SURVIVOR_HALF, time_limit_s=60)
    eps = 0.99 * c.upper_bound_rad
    centres, halves = c.survivor_centres, c.survivor_half_sides
    if len(centres) == 0:
        return {"survivors": 0}
    pick = rng.choice(len(centres), size=min(sample, len(centres)), replace=False)
    kids_pruned = all_kids = halves_pruned = all_halves = 0
    for k in pick:
        centre, h = centres[k], halves[k] / 2
        for sx in (-1, 1):
            for sy in (-1, 1):
                for sz in (-1, 1):
                    all_kids += 1
                    kids_pruned += not _core.cube_feasible(centre + h * np.array([sx, sy, sz]), h, eps,
                                                           p.rays1, p.rays2)
        for axis in range(3):
            for side in (-1, 1):
                off = np.zeros(3)
                off[axis] = side * h
                all_halves += 1
                halves_pruned += not _core.cube_feasible(centre + off, math.sqrt(3) * h, eps, p.rays1, p.rays2)
    return {"survivors": len(centres), "half": float(halves[0]), "kids": kids_pruned / all_kids,
            "halves": halves_pruned / all_halves}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--sample", type=int, default=400)
    ap.add_argument("--time-limit", type=float, default=10.0)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    print(f"{'family':10s} {'seed':>4s} {'survivors':>9s} {'half':>7s} {'children pruned':>16s} "
          f"{'half-boxes pruned':>18s} {'UB0 px':>8s} {'UB px':>8s} {'UB0/UB':>7s} {'status':>10s}")
    for fam, kw in FAMILIES.items():
        for seed in range(a.seeds):
            p = make_problem("sideways", a.n, seed=seed, focal_px=F_PX, noise_px=0.5, **kw)
            sp = split_pattern(p, a.sample, rng)
            t0 = time.perf_counter()
            c = certinit.certify_relative_pose(p.rays1, p.rays2, gap_tol=0.01, region_factor=0.0,
                                               time_limit_s=a.time_limit)
            _ = time.perf_counter() - t0
            ub0, ub = c.stats.initial_upper_bound_rad * F_PX, c.upper_bound_rad * F_PX
            kids = f"{100 * sp['kids']:.0f} %" if sp["survivors"] else "-"
            halves = f"{100 * sp['halves']:.0f} %" if sp["survivors"] else "-"
            print(f"{fam:10s} {seed:4d} {sp['survivors']:9d} {sp.get('half', 0):7.4f} {kids:>16s} {halves:>18s} "
                  f"{ub0:8.4f} {ub:8.4f} {ub0 / ub:7.4f} {c.status.value:>10s}", flush=True)


if __name__ == "__main__":
    main()
