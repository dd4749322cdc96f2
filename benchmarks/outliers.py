"""The outlier search (``max_outliers``, docs/method.md §10): its cost against the same pair without the outliers,
and the shared real projects' INCONSISTENT pairs.

Not a test. Two tables (docs/benchmarks.md, "Outlier sets"):

    python benchmarks/outliers.py synthetic [--seeds 3] [--n 100]
    python benchmarks/outliers.py real DIR [--projects kermit sacre_coeur ...]

``synthetic``: perspective pairs (60° field of view, f = 800 px, 0.5 px noise) with 0–20 % injected outliers
(``certinit.synthetic.perspective_pair``); τ = 4 px. "clean" certifies the inliers alone (the normal engine with τ,
default settings); "with K" certifies all correspondences with ``max_outliers`` = N / 4 (the outlier search, then the
kept set's certificate, default settings). Reported: the kept count, whether every true inlier was kept, the status
and the proven bound, and both wall times (2 threads).

``real``: DIR holds the extracted shared projects (``tar xJf real-projects.tar.xz -C DIR``). Every verified pair is
decided first (``stop_if_ambiguous``, no extent stage, as ``certify --decide-only``); each INCONSISTENT one then gets
the outlier search (K = N / 4, τ = 4 px at the pair's focal length, 60 s), as ``certify --max-outliers`` runs it.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

import certinit
from certinit.synthetic import perspective_pair

TAU_PX = 4.0


def synthetic(seeds: int, n: int, threads: int) -> None:
    tau = math.atan2(TAU_PX, 800.0)
    print(f"{'outliers':>8s} {'seed':>4s} {'N':>4s} {'bad':>4s} {'kept':>5s} {'bound':>5s} {'all in':>6s} "
          f"{'status':>13s} {'clean s':>8s} {'with K s':>8s} {'search s':>8s} {'ratio':>6s}")
    ratios = {}
    for ratio in (0.0, 0.01, 0.02, 0.05, 0.10, 0.15, 0.20):
        for seed in range(seeds):
            p = perspective_pair(n, fov_deg=60.0, focal_px=800.0, noise_px=0.5, outlier_ratio=ratio, seed=seed)
            t0 = time.perf_counter()
            certinit.certify_relative_pose(p.rays1[p.inliers], p.rays2[p.inliers], max_error_rad=tau,
                                           threads=threads)
            t_clean = time.perf_counter() - t0
            t0 = time.perf_counter()
            c = certinit.certify_relative_pose(p.rays1, p.rays2, max_error_rad=tau, max_outliers=n // 4,
                                               threads=threads)
            t_k = time.perf_counter() - t0
            o = c.outliers
            all_in = set(np.flatnonzero(p.inliers)) <= set(o.kept.tolist())
            ratios.setdefault(ratio, []).append(t_k / t_clean)
            print(f"{ratio:8.2f} {seed:4d} {n:4d} {int((~p.inliers).sum()):4d} {o.kept_count:5d} "
                  f"{o.max_inliers_bound:5d} {str(all_in):>6s} {o.status.name:>13s} {t_clean:8.2f} {t_k:8.2f} "
                  f"{o.elapsed_s:8.2f} {t_k / t_clean:6.1f}")
    print("median ratio (with K / clean) by outlier share: "
          + ", ".join(f"{r:.0%}: {statistics.median(v):.1f}×" for r, v in ratios.items()))


def real(root: str, projects: list, threads: int) -> None:
    from certinit.colmap.reader import BearingCache, pair_correspondences, read_project
    from certinit.runner.pair import CertifySettings, certify_correspondences, certify_with_settings_outliers
    from certinit.runner.pair import pair_focal_px

    decide = CertifySettings(stop_if_ambiguous=True, bound_extents=False)
    print(f"{'project':12s} {'pair':34s} {'N':>5s} {'kept':>5s} {'bound':>5s} {'status':>13s} {'removed':>7s} "
          f"{'worst px':>9s} {'kept UB px':>10s} {'kept':>10s} {'decide s':>8s} {'search s':>8s} {'total s':>8s}")
    for name in projects:
        db = f"{root}/{name}/database.db"
        project = read_project(db)
        cache = BearingCache(project)
        for pid in sorted(project.geometries):
            pc = pair_correspondences(project, pid, cache)
            if pc.error is not None or pc.num_used < 15:
                continue
            f = pair_focal_px(project, pc.image_id1, pc.image_id2)
            t0 = time.perf_counter()
            cert = certify_correspondences(pc, decide, focal_px=f, threads=threads, refine=False)
            t_dec = time.perf_counter() - t0
            if cert.status is not certinit.CertificateStatus.INCONSISTENT:
                continue
            k = max(5, pc.num_used // 4)
            s = CertifySettings(max_outliers=k, time_limit_s=60.0)
            t0 = time.perf_counter()
            oc = certify_with_settings_outliers(pc, s, focal_px=f, threads=threads, start=cert.cam2_from_cam1)
            t_k = time.perf_counter() - t0
            o = oc.outliers
            worst = max((math.tan(min(float(o.errors_rad[i]), 1.55)) * f for i in o.removed), default=0.0)
            kept_ub = math.tan(oc.upper_bound_rad) * f if o.kept_count >= 5 else math.nan
            print(f"{name:12s} {pc.name1 + ' ' + pc.name2:34s} {pc.num_used:5d} {o.kept_count:5d} "
                  f"{o.max_inliers_bound:5d} {o.status.name:>13s} {o.outlier_count:7d} {worst:9.1f} "
                  f"{kept_ub:10.2f} {oc.status.name if o.kept_count >= 5 else '-':>10s} {t_dec:8.2f} "
                  f"{o.elapsed_s:8.2f} {t_k:8.2f}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="what", required=True)
    a1 = sub.add_parser("synthetic")
    a1.add_argument("--seeds", type=int, default=3)
    a1.add_argument("--n", type=int, default=100)
    a1.add_argument("--threads", type=int, default=2)
    a2 = sub.add_parser("real")
    a2.add_argument("root")
    a2.add_argument("--projects", nargs="+", default=["kermit", "bundler_et", "sacre_coeur"])
    a2.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    # Warm-up (thread pool, imports, pycolmap) so that the first row is timed like the others.
    p = perspective_pair(30, seed=99)
    certinit.certify_relative_pose(p.rays1, p.rays2, max_error_rad=0.005)
    if a.what == "synthetic":
        synthetic(a.seeds, a.n, a.threads)
    else:
        real(a.root, a.projects, a.threads)


if __name__ == "__main__":
    main()
