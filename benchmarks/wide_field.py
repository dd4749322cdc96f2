#!/usr/bin/env python
"""certinit per pair against COLMAP's two-view estimation on generic wide-field pairs (issue 32, item 4; not a test).

The pairs: :func:`certinit.synthetic.perspective_pair` with a pinhole camera 1600×1200 px, f = 1200 px (horizontal
field 67.4°), principal point at the image centre; points drawn uniformly over image 1 at depths 4–12 baselines and
kept where image 2 sees them in front of it; camera 2 moved sideways (centre at +x, baseline 1) and rotated by
``--rotation-deg`` (5°) about a random axis; N(0, 1 px²) noise on both pixel coordinates of both views; every
correspondence an inlier. Pair ``j`` of every size uses seed ``--seed + j`` (the same motion at every N).

Per pair, in the same run, each repeat timing every method once in this order (wall time of the call alone;
the table gives medians of ``--repeats`` after one untimed warm-up call of each method on the first pair):

* ``COLMAP``: ``pycolmap.estimate_calibrated_two_view_geometry(camera1, points1, camera2, points2, matches,
  options)`` on the pixel matches, default ``TwoViewGeometryOptions`` with ``compute_relative_pose = True`` (as
  benchmarks/project.py), ``ransac.random_seed = 0``, once per ``ransac.num_threads`` setting of
  ``--colmap-threads`` (2 and 1: 2 threads were slower than 1 at small N on a 2-core machine);
* ``full``: ``certinit.certify_relative_pose`` on the bearings of the same pixels through the same
  ``pycolmap.Camera`` (``cam_ray_from_img``), with ``certinit certify``'s defaults: τ = atan(4 px / f), gap 1 % (and
  its ``--gap-abs`` 1e-6 rad), 60 s, region factor 1.5, thresholds 2° / 10°, on to the gap past a witness, the extent
  stage with its budgets (50 000 cubes, 10 s), ``threads = --threads``; the API's own RANSAC start
  (``initial_pose=None``) and its refinement (``refine=True``; certify refines only the pairs its write policy
  passes). The extent stage's and the refinement's own times (``extent_seconds``, ``refine_seconds``) are printed
  beside it;
* ``decide``: the same call with ``stop_if_ambiguous=True, bound_extents=False, refine=False``
  (``certify --decide-only``, whose refinement is left out here);
* ``gap``: to the gap, no extent stage, no refinement
  (``bound_extents=False, refine=False``).

Per N the table prints median times over the pairs (each pair's time the median of its repeats), the ratios of
those medians to the faster COLMAP setting's, the first mode's statuses (counted), and its medians over the pairs of
UB and LB in pixels (tan(angle)·f), the largest relative gap, the median proven/achieved rotation and
baseline-direction extents (degrees) and how many extent stages completed (within tolerance or capped); those come
from each pair's last repeat (UB and LB do not change between repeats; extents that a stage's time budget ended
may; the extent stage's and the refinement's times are that repeat's). Then the range of the ratios over N, which
COLMAP setting was the faster, COLMAP's configs and inlier counts, and the statuses of the other modes.

    python benchmarks/wide_field.py
    python benchmarks/wide_field.py --sizes 29,512,6572 --pairs-per-size 3 --repeats 3 --json out.json
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import statistics
import subprocess
import time
from collections import Counter
from typing import Any, Callable, Dict, List, Tuple

import numpy as np
import pycolmap

import certinit
from certinit.synthetic import perspective_pair, project_perspective

WIDTH, HEIGHT, FOCAL = 1600, 1200, 1200.0
FOV_DEG = math.degrees(2.0 * math.atan(WIDTH / 2 / FOCAL))  # 67.38°: perspective_pair's image is then 1600×1200
TAU_PX = 4.0  # certify's --max-error-px
GAP_ABS = 1e-6  # certify's --gap-abs (the API's default is 1e-9)
SIZES = (29, 64, 128, 256, 512, 1024, 2048, 4096, 6572)
MODES = ("full", "decide", "gap")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def make_pair(n: int, seed: int, rotation_deg: float, noise_px: float) -> Dict[str, Any]:
    """A generic wide-field pair: pixels of both views, the matches, and the bearings through the camera."""
    p = perspective_pair(n, fov_deg=FOV_DEG, focal_px=FOCAL, noise_px=noise_px, motion="sideways", seed=seed,
                         depth_range=(4.0, 12.0), rotation_deg=rotation_deg, aspect=HEIGHT / WIDTH)
    w, h = p.meta["width_px"], p.meta["height_px"]
    # the noisy pixels the generator back-projected (its rays are exactly those pixels' bearings)
    px1 = project_perspective(p.rays1, FOCAL, w, h)
    px2 = project_perspective(p.rays2, FOCAL, w, h)
    cam = pycolmap.Camera(model="PINHOLE", width=WIDTH, height=HEIGHT, camera_id=1,
                          params=[FOCAL, FOCAL, WIDTH / 2, HEIGHT / 2])
    cam.has_prior_focal_length = True
    rays1 = np.ascontiguousarray(cam.cam_ray_from_img(px1))
    rays2 = np.ascontiguousarray(cam.cam_ray_from_img(px2))
    matches = np.c_[np.arange(n), np.arange(n)].astype(np.uint32)
    return {"n": n, "seed": seed, "cam": cam, "px1": px1, "px2": px2, "matches": matches, "rays1": rays1,
            "rays2": rays2, "outside": int(np.sum((px1 < 0) | (px1 > [WIDTH, HEIGHT]))
                                          + np.sum((px2 < 0) | (px2 > [WIDTH, HEIGHT])))}


def colmap_options(threads: int) -> Any:
    opts = pycolmap.TwoViewGeometryOptions()
    opts.compute_relative_pose = True
    opts.ransac.random_seed = 0
    opts.ransac.num_threads = threads
    return opts


def certinit_kwargs(mode: str, threads: int) -> Dict[str, Any]:
    kw: Dict[str, Any] = dict(gap_tol=0.01, gap_abs=GAP_ABS, time_limit_s=60.0, threads=threads,
                              max_error_rad=math.atan2(TAU_PX, FOCAL))
    if mode == "decide":
        kw.update(stop_if_ambiguous=True, bound_extents=False, refine=False)
    elif mode == "gap":
        kw.update(bound_extents=False, refine=False)
    elif mode != "full":
        raise ValueError(f"unknown mode {mode!r}")
    return kw


def colmap_key(threads: int) -> str:
    return f"COLMAP t{threads}"


def runners(pair: Dict[str, Any], modes: Tuple[str, ...], threads: int,
            colmap_threads: Tuple[int, ...]) -> Dict[str, Callable[[], Any]]:
    out: Dict[str, Callable[[], Any]] = {}
    for t in colmap_threads:
        opts = colmap_options(t)
        out[colmap_key(t)] = functools.partial(pycolmap.estimate_calibrated_two_view_geometry, pair["cam"],
                                               pair["px1"], pair["cam"], pair["px2"], pair["matches"], opts)
    for m in modes:
        out[m] = functools.partial(certinit.certify_relative_pose, pair["rays1"], pair["rays2"],
                                   **certinit_kwargs(m, threads))
    return out


def px(a: float) -> float:
    return math.tan(a) * FOCAL if math.isfinite(a) else math.nan


def describe(cert: Any) -> Dict[str, Any]:
    return {"status": cert.status.name, "ub_px": px(cert.upper_bound_rad), "lb_px": px(cert.lower_bound_rad),
            "gap_rel": cert.relative_gap, "gap_reached": bool(cert.gap_reached), "ambiguous": bool(cert.ambiguous),
            "pinned": bool(cert.region_pinned), "cubes": int(cert.stats.cubes_tested),
            "rot_proven_deg": float(cert.rotation_extent_deg), "trans_proven_deg": float(cert.translation_extent_deg),
            "rot_achieved_deg": float(cert.rotation_extent_achieved_deg),
            "trans_achieved_deg": float(cert.translation_extent_achieved_deg),
            "extents_complete": cert.extents_complete, "extent_seconds": float(cert.extent_seconds),
            "refine_seconds": float(cert.refine_seconds), "engine_seconds": float(cert.elapsed_s)}


def run_pair(pair: Dict[str, Any], modes: Tuple[str, ...], threads: int, colmap_threads: Tuple[int, ...],
             repeats: int) -> Dict[str, Any]:
    runs = runners(pair, modes, threads, colmap_threads)
    times: Dict[str, List[float]] = {k: [] for k in runs}
    last: Dict[str, Any] = {}
    for _ in range(max(repeats, 1)):
        for k, f in runs.items():
            t0 = time.perf_counter()
            last[k] = f()
            times[k].append(time.perf_counter() - t0)
    rec: Dict[str, Any] = {"n": pair["n"], "seed": pair["seed"], "pixels_outside_image": pair["outside"],
                           "seconds": {k: statistics.median(v) for k, v in times.items()},
                           "all_seconds": times,
                           "colmap": {k: {"config": pycolmap.TwoViewGeometryConfiguration(last[k].config).name,
                                          "inliers": int(len(last[k].inlier_matches))}
                                      for k in runs if k.startswith("COLMAP")}}
    for m in modes:
        rec[m] = describe(last[m])  # the last repeat's certificate (the same bounds every repeat)
    return rec


def med(xs: List[float]) -> float:
    xs = [x for x in xs if math.isfinite(x)]
    return statistics.median(xs) if xs else math.nan


def summarise(recs: List[Dict[str, Any]], modes: Tuple[str, ...], colmap_threads: Tuple[int, ...]) -> Dict[str, Any]:
    s: Dict[str, Any] = {"n": recs[0]["n"], "pairs": len(recs)}
    ck = [colmap_key(t) for t in colmap_threads]
    s["seconds"] = {k: med([r["seconds"][k] for r in recs]) for k in ck + list(modes)}
    # the ratios are to the faster of the COLMAP settings timed (median over the pairs)
    s["colmap_base"] = min(ck, key=lambda k: s["seconds"][k])
    s["ratio"] = {m: s["seconds"][m] / s["seconds"][s["colmap_base"]] for m in modes}
    s["colmap_inliers_min"] = min(r["colmap"][k]["inliers"] for r in recs for k in ck)
    s["colmap_configs"] = dict(Counter(r["colmap"][k]["config"] for r in recs for k in ck))
    for m in modes:
        d = [r[m] for r in recs]
        s[m] = {"statuses": dict(Counter(x["status"] for x in d)), "ub_px": med([x["ub_px"] for x in d]),
                "lb_px": med([x["lb_px"] for x in d]), "gap_rel_max": max(x["gap_rel"] for x in d),
                "rot_proven_deg": med([x["rot_proven_deg"] for x in d]),
                "rot_achieved_deg": med([x["rot_achieved_deg"] for x in d]),
                "trans_proven_deg": med([x["trans_proven_deg"] for x in d]),
                "trans_achieved_deg": med([x["trans_achieved_deg"] for x in d]),
                "extents_complete": sum(1 for x in d if x["extents_complete"]),
                "refine_seconds": med([x["refine_seconds"] for x in d]),
                "extent_seconds": med([x["extent_seconds"] for x in d])}
    return s


def statuses(c: Dict[str, int]) -> str:
    short = {"OPTIMAL": "OPT", "AMBIGUOUS": "AMB", "INCONSISTENT": "INC", "TIME_LIMIT": "TIME",
             "CUBE_LIMIT": "CUBE", "RESOLUTION_LIMIT": "RES"}
    return ",".join(f"{short.get(k, k)}{v}" for k, v in sorted(c.items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)), help="comma-separated N")
    ap.add_argument("--pairs-per-size", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=3, help="timed repeats per pair (median)")
    ap.add_argument("--modes", default="full,decide,gap", help=f"comma-separated certinit modes of {MODES}")
    ap.add_argument("--threads", type=int, default=2, help="certinit's threads argument")
    ap.add_argument("--colmap-threads", default="2,1",
                    help="comma-separated ransac.num_threads settings of COLMAP, each timed; the ratios are to the "
                         "faster one per N")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rotation-deg", type=float, default=5.0)
    ap.add_argument("--noise-px", type=float, default=1.0)
    ap.add_argument("--json", help="write every pair's measurements and the summary as JSON to PATH")
    a = ap.parse_args()
    sizes = [int(x) for x in a.sizes.split(",") if x.strip()]
    modes = tuple(m.strip() for m in a.modes.split(",") if m.strip())
    cthreads = tuple(int(x) for x in a.colmap_threads.split(",") if x.strip())
    if not modes or any(m not in MODES for m in modes):
        ap.error(f"--modes must be a comma-separated subset of {MODES}")
    if not cthreads or not sizes:
        ap.error("--sizes and --colmap-threads need at least one value")
    pycolmap.logging.minloglevel = 2
    pycolmap.set_random_seed(0)

    # untimed warm-up of every method (thread pools, first-call costs)
    for f in runners(make_pair(sizes[0], a.seed, a.rotation_deg, a.noise_px), modes, a.threads, cthreads).values():
        f()

    commit = subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    intro = [
        f"generic wide-field pairs: {WIDTH}x{HEIGHT} px, f = {FOCAL:g} px, {a.noise_px:g} px noise, sideways, "
        f"{a.rotation_deg:g} deg rotation, all inliers; {a.pairs_per_size} pair(s) per N, median of {a.repeats} "
        f"repeat(s); certinit threads={a.threads}; COLMAP ransac.num_threads "
        + " and ".join(map(str, cthreads)) + f"; commit {commit}",
        "ms: median over the pairs of each pair's median; C tK = COLMAP with ransac.num_threads=K; x/C = certinit "
        "ms / the faster COLMAP setting's ms; "
        + ("extent, refine = full's extent stage and refinement ms (the last repeat's, median over the pairs; both "
           "inside full's ms); " if "full" in modes else "")
        + "status, UB/LB px (median), gap % (max), extents (median proven/achieved deg: rotation, baseline "
        f"direction), ext ok (extent stages complete or capped) of {modes[0]}",
    ]
    for line in intro:
        print(line, flush=True)
    ck = [colmap_key(t) for t in cthreads]
    cols = [f"{'N':>5}"] + [f"{'C t' + str(t):>7}" for t in cthreads] + [f"{m:>8}" for m in modes] + \
        [f"{m + '/C':>8}" for m in modes]
    extra = [f"{'extent':>7}", f"{'refine':>6}"] if "full" in modes else []
    head = " ".join(cols + extra + [f"{'status':>9}", f"{'UB px':>6}", f"{'LB px':>6}", f"{'gap %':>5}",
                                    f"{'rot deg':>11}", f"{'base deg':>11}", f"{'ext ok':>6}"])
    print(head, flush=True)
    lines = intro + [head]
    recs: List[Dict[str, Any]] = []
    summ: List[Dict[str, Any]] = []
    for n in sizes:
        rs = [run_pair(make_pair(n, a.seed + j, a.rotation_deg, a.noise_px), modes, a.threads, cthreads, a.repeats)
              for j in range(max(a.pairs_per_size, 1))]
        recs += rs
        s = summarise(rs, modes, cthreads)
        summ.append(s)
        d = s[modes[0]]
        sec = s["seconds"]
        cells = [f"{n:5d}"] + [f"{1e3 * sec[k]:7.1f}" for k in ck] + [f"{1e3 * sec[m]:8.1f}" for m in modes] + \
            [f"{s['ratio'][m]:8.1f}" for m in modes]
        if "full" in modes:
            cells += [f"{1e3 * s['full']['extent_seconds']:7.1f}", f"{1e3 * s['full']['refine_seconds']:6.1f}"]
        cells += [f"{statuses(d['statuses']):>9}", f"{d['ub_px']:6.3f}", f"{d['lb_px']:6.3f}",
                  f"{100 * d['gap_rel_max']:5.2f}",
                  f"{d['rot_proven_deg']:5.2f}/{d['rot_achieved_deg']:5.2f}",
                  f"{d['trans_proven_deg']:5.2f}/{d['trans_achieved_deg']:5.2f}",
                  f"{d['extents_complete']:>3d}/{s['pairs']:<2d}"]
        line = " ".join(cells)
        print(line, flush=True)
        lines.append(line)
    tail = []
    for m in modes:
        rr = [s["ratio"][m] for s in summ]
        tail.append(f"ratio certinit {m} / the faster COLMAP over N = {sizes[0]}..{sizes[-1]}: "
                    f"{min(rr):.1f}-{max(rr):.1f}x")
    tail.append("faster COLMAP setting per N: " + ", ".join(f"{s['n']}: {s['colmap_base']}" for s in summ))
    tail.append("COLMAP configs (all settings, pairs): " + ", ".join(
        f"{s['n']}: " + statuses(s["colmap_configs"]) + f" min inliers {s['colmap_inliers_min']}" for s in summ))
    if len(modes) > 1:
        tail.append("statuses of the other modes: " + "; ".join(
            f"N={s['n']} {m} {statuses(s[m]['statuses'])}" for s in summ for m in modes[1:]))
    for line in tail:
        print(line)
    lines += tail
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"commit": commit, "args": vars(a), "table": lines, "sizes": summ, "pairs": recs}, fh,
                      indent=1, default=str)


if __name__ == "__main__":
    main()
