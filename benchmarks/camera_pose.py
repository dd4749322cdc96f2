"""Camera-pose benchmark: first-order vs zeroth-order bound, side by side, plus pycolmap's P3P for scale.

Not a test. Synthetic cameras: 60° field of view, f = 800 px, 0.5 px noise, depths 2–6, N = 4, 10, 50, 500,
several seeds. Prints per problem: time, cubes, UB, LB, gap (radians and pixels) for both bounds, and the
zeroth/first ratios of cubes and time measured in the same run.

    python benchmarks/camera_pose.py                  # N = 4, 10, 50, 500, seeds 0-2, zeroth limited to 120 s
    python benchmarks/camera_pose.py --quick          # seeds 0-1, zeroth limited to 30 s
    python benchmarks/camera_pose.py --socp-only      # only the SOCP backend comparison

The last table compares the two ways of solving the per-cube SOCP: the clarabel Rust crate inside the native
engine (what certinit uses; timed through the `_core.camera_cube_test` hook, one cube test = one SOCP of 10 cones
and the δr ball at fine levels) and the clarabel Python package on the same problem shape (scipy matrices
built per solve, as a Python-side search would).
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


def socp_backends(reps: int = 400) -> None:
    """Per-SOCP time: the Rust crate inside the engine vs the clarabel Python package, same problem shape."""
    import clarabel
    import scipy.sparse as sp
    from scipy.spatial.transform import Rotation

    from certinit import _core

    p = camera_pose_problem(10, seed=0, focal_px=F_PX, noise_px=0.5)
    c = certinit.certify_camera_pose(p.points3D, p.rays)
    r0 = Rotation.from_matrix(c.rotation).as_rotvec()
    rng = np.random.default_rng(0)
    half = 1e-3
    centres = [r0 + rng.uniform(-3, 3, size=3) * half for _ in range(reps)]
    t0 = time.perf_counter()
    for cen in centres:
        _core.camera_cube_test(cen, half, 0.99 * c.upper_bound_rad, p.points3D, p.rays, "first")
    rust_ms = 1e3 * (time.perf_counter() - t0) / reps
    # The same SOCP shape in the Python package: 10 cones of dimension 3 plus the 4-dimensional ball, 6 unknowns.
    x = p.points3D - p.points3D.mean(0)
    x /= np.sqrt((x ** 2).sum(1).mean())
    t0 = time.perf_counter()
    for cen in centres:
        rbar = Rotation.from_rotvec(cen).as_matrix()
        w = p.rays @ rbar
        alpha = 0.99 * c.upper_bound_rad + 1.5e-6
        rows, b = [], []
        for xi, wi in zip(x, w):
            e1 = np.cross(wi, [1.0, 0, 0] if abs(wi[0]) < 0.9 else [0, 1.0, 0])
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(wi, e1)
            for t in (np.sin(alpha) * wi, np.cos(alpha) * e1, np.cos(alpha) * e2):
                rows.append(np.r_[t, np.cross(t, xi)])
                b.append(t @ xi)
        rows += [np.zeros(6)] + [np.r_[np.zeros(3), -np.eye(3)[k] / 1.7e-3] for k in range(3)]
        b += [1.0, 0.0, 0.0, 0.0]
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        solver = clarabel.DefaultSolver(sp.csc_matrix((6, 6)), np.zeros(6), sp.csc_matrix(np.array(rows)),
                                        np.array(b), [clarabel.SecondOrderConeT(3)] * len(x)
                                        + [clarabel.SecondOrderConeT(4)], settings)
        solver.solve()
    py_ms = 1e3 * (time.perf_counter() - t0) / reps
    print(f"per-cube SOCP, N=10, half-side {half:g}: Rust crate in the engine {rust_ms:.3f} ms (whole cube test, "
          f"one thread) vs clarabel Python package {py_ms:.3f} ms (matrices + solve) -> {py_ms / rust_ms:.1f}x")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--socp-only", action="store_true")
    args = ap.parse_args()
    if args.socp_only:
        socp_backends()
        return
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
    print()
    socp_backends()


if __name__ == "__main__":
    main()
