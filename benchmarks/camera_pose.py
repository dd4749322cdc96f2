"""Camera-pose benchmark: first-order vs zeroth-order bound, side by side, plus pycolmap's P3P for scale.

Not a test. Synthetic cameras: 60° field of view, f = 800 px, 0.5 px noise, depths 2–6, N = 4, 10, 50, 500,
several seeds. Prints per problem: time, cubes, UB, LB, gap (radians and pixels) for both bounds, and the
zeroth/first ratios of cubes and time measured in the same run.

    python benchmarks/camera_pose.py                  # N = 4, 10, 50, 500, seeds 0-2, zeroth limited to 120 s
    python benchmarks/camera_pose.py --quick          # seeds 0-1, zeroth limited to 30 s
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pycolmap

import certinit
from certinit.synthetic import camera_pose_problem

F_PX = 800.0


def p3p_ms(p) -> float:
    """pycolmap's LO-RANSAC P3P + refinement on the pixels (the estimator COLMAP registers images with)."""
    width = 2 * F_PX * np.tan(np.radians(30))
    cam = pycolmap.Camera.create_from_model_id(0, pycolmap.CameraModelId.PINHOLE, F_PX, int(width), int(width))
    cam.params = [F_PX, F_PX, width / 2, width / 2]
    xy = F_PX * p.rays[:, :2] / p.rays[:, 2:3] + width / 2
    t0 = time.perf_counter()
    pycolmap.estimate_and_refine_absolute_pose(xy, p.points3D, cam)
    return 1e3 * (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    seeds = (0, 1) if args.quick else (0, 1, 2)
    zeroth_limit = 30.0 if args.quick else 120.0
    print(f"camera pose, 60° FoV, f = {F_PX:.0f} px, 0.5 px noise, gap 1 %, "
          f"{pycolmap.__version__=}, zeroth-order time limit {zeroth_limit:.0f} s")
    head = (f"{'problem':<12} {'bound':<6} {'time s':>8} {'cubes':>9} {'UB px':>8} {'LB px':>8} {'gap %':>6} "
            f"{'status':<11} {'ms/cube':>8}")
    print(head)
    print("-" * len(head))
    ratios = []
    for n in (4, 10, 50, 500):
        for seed in seeds:
            p = camera_pose_problem(n, seed=seed, focal_px=F_PX, noise_px=0.5)
            res = {}
            for bound in ("first", "zeroth"):
                c = certinit.certify_camera_pose(p.points3D, p.rays, bound=bound,
                                                 time_limit_s=zeroth_limit if bound == "zeroth" else 120.0)
                res[bound] = c
                ms = 1e3 * c.stats.search_seconds / max(1, c.stats.cubes_tested)
                print(f"{'N=%d s%d' % (n, seed):<12} {bound:<6} {c.elapsed_s:8.2f} {c.stats.cubes_tested:9d} "
                      f"{c.upper_bound_px(F_PX):8.4f} {c.lower_bound_px(F_PX):8.4f} {100 * c.relative_gap:6.2f} "
                      f"{c.status.value:<11} {ms:8.3f}", flush=True)
            a, b = res["first"], res["zeroth"]
            ratios.append((n, seed, b.stats.cubes_tested / max(1, a.stats.cubes_tested), b.elapsed_s / a.elapsed_s,
                           b.status.value, p3p_ms(p)))
    print()
    print(f"{'problem':<12} {'cubes zeroth/first':>19} {'time zeroth/first':>18} {'zeroth status':<14} "
          f"{'P3P+refine ms':>13}")
    for n, seed, rc, rt, st, ms in ratios:
        print(f"{'N=%d s%d' % (n, seed):<12} {rc:19.1f} {rt:18.1f} {st:<14} {ms:13.2f}")
    print("(ratios are lower bounds where the zeroth-order search hit its time limit)")


if __name__ == "__main__":
    main()
