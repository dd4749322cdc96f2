"""Ablation of default mode's additions to the paper's algorithm, measured side by side on the same problems.

Not a test. Each row switches one addition off (every setting is sound; only the work changes):

    python benchmarks/ablation.py [--quick]
"""

from __future__ import annotations

import argparse
import time

import certinit
from certinit.synthetic import make_problem

VARIANTS = [
    ("default", "default", None),
    ("no coupled test", "default", {"coupled_max_half": 0.0}),
    ("coupled test at every size", "default", {"coupled_max_half": 10.0}),
    ("no directional margin", "default", {"directional": False}),
    ("directional margin on all 64", "default", {"directional_prefix": 10**9}),
    ("no point-dependent radius", "default", {"point_dependent": False, "directional": False}),
    ("with the paper's strip test", "default", {"strip_test": True}),
    ("pivot: best of first 12", "default", {"pivot_scan": 12}),
    ("all correspondences per cube", "default", {"max_constraints": 10**9}),
    ("paper", "paper", None),
]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--time-limit", type=float, default=30.0)
    a = ap.parse_args()
    probs = [("60deg N=29", make_problem("sideways", 29, seed=0)),
             ("60deg N=100", make_problem("sideways", 100, seed=0)),
             ("60deg N=794", make_problem("sideways", 794, seed=0))]
    if not a.quick:
        probs.append(("40deg N=16 s1", make_problem("sideways", 16, seed=1, fov_deg=40)))
    # Warm-up (thread pool, imports, pycolmap) so that the first row is timed like the others.
    certinit.certify_relative_pose(probs[0][1].rays1, probs[0][1].rays2)
    print(f"{'problem':15s} {'variant':30s} {'cubes':>9s} {'time s':>8s} {'us/cube':>8s} {'rel. cubes':>10s} "
          f"{'rel. time':>9s}")
    for name, p in probs:
        base = None
        for label, mode, ab in VARIANTS:
            t0 = time.perf_counter()
            c = certinit.certify_relative_pose(p.rays1, p.rays2, mode=mode, time_limit_s=a.time_limit, _ablation=ab)
            dt = time.perf_counter() - t0
            if base is None:
                base = (c.stats.cubes_tested, dt)
            us_per_cube = 1e6 * c.stats.search_seconds / max(c.stats.cubes_tested, 1)
            print(f"{name:15s} {label:30s} {c.stats.cubes_tested:9d} {dt:8.3f} {us_per_cube:8.2f} "
                  f"{c.stats.cubes_tested / base[0]:10.2f} {dt / base[1]:9.2f}  {c.status.value}", flush=True)


if __name__ == "__main__":
    main()
