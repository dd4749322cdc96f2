#!/usr/bin/env python
"""Accuracy against ground truth of what ``certinit certify`` writes (issue 28; not a test).

For a project folder with ``database.db`` and ``gt.json`` (the format of ``../shared/data/gt-projects.tar.xz``,
made by ``../shared/tools/build_real.py --gt``): a copy of the database is certified with the CLI's defaults
(written for real), then for every pair the write policy passed (``written_pose`` set) the rotation and
baseline-direction errors against the ground truth of
- the L∞-optimal pose (the certificate's ``qw..tz``),
- the refined pose (``rqw..rtz``),
- COLMAP's own row (the original database),
- the row the database holds after certify (written or kept),
and, per written pair, whether it is worse than COLMAP's by more than max(0.1°, 50 %) in either angle.
``--global-mapping`` also runs ``pycolmap.global_mapping`` on both databases and compares every image pair's
relative rotation and baseline direction in the models with the ground truth (alignment-free).

Usage: python benchmarks/gt_accuracy.py PROJECT_DIR [...] [--global-mapping] [--json FILE]
       (no folder: the shared fountain project, unpacked into a temporary directory)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any, Dict, Optional, Tuple

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
WORSE_ABS_DEG = 0.1
WORSE_REL = 0.5


def rot_err_deg(A: np.ndarray, B: np.ndarray) -> float:
    """Angle of AᵀB, degrees; through scipy's nearest rotation (the ground truth's matrices are orthonormal only to
    ~1e-6, which the trace formula's arccos turns into errors of ~0.1° at small angles)."""
    from scipy.spatial.transform import Rotation
    return math.degrees(float(np.linalg.norm(Rotation.from_matrix(A.T @ B).as_rotvec())))


def dir_err_deg(Ra: np.ndarray, ta: np.ndarray, Rb: np.ndarray, tb: np.ndarray) -> float:
    a, b = -Ra.T @ ta, -Rb.T @ tb
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b)))


def stored_poses(db: str) -> Dict[int, Tuple[np.ndarray, np.ndarray]]:
    """pair id -> cam2_from_cam1 (R, t) of every row with a pose (read through pycolmap, on a copy)."""
    import pycolmap
    tmp = tempfile.mkdtemp(prefix="certinit-gt-read-")
    try:
        cp = os.path.join(tmp, "d.db")
        shutil.copy(db, cp)
        with pycolmap.Database.open(cp) as d:
            ids, tvgs = d.read_two_view_geometries()
            return {int(i): (np.asarray(g.cam2_from_cam1.rotation.matrix()), np.asarray(g.cam2_from_cam1.translation))
                    for i, g in zip(ids, tvgs) if g.cam2_from_cam1 is not None}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def gt_pairs(gt: dict) -> Dict[Tuple[str, str], Tuple[np.ndarray, np.ndarray]]:
    """(name0, name1) -> (R, t) of cam1_from_cam0, both orders."""
    out = {}
    for p in gt["pairs"]:
        R, t = np.asarray(p["R_cam1_from_cam0"], float), np.asarray(p["t_cam1_from_cam0"], float)
        out[(p["image0"], p["image1"])] = (R, t)
        out[(p["image1"], p["image0"])] = (R.T, -R.T @ t)
    return out


def _pose(row: dict, q: str, t: str) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    from certinit.rotations import matrix_from_quat_wxyz
    if row.get(q + "w") is None:
        return None
    return (matrix_from_quat_wxyz([row[q + k] for k in "wxyz"]), np.array([row[t + k] for k in "xyz"], float))


def evaluate(folder: str, workers: int = 2) -> Dict[str, Any]:
    from certinit.colmap.writer import read_certificates
    from certinit.runner.project import certify_project
    gt = json.load(open(os.path.join(folder, "gt.json"), encoding="utf-8"))
    G = gt_pairs(gt)
    tmp = tempfile.mkdtemp(prefix="certinit-gt-")
    db = os.path.join(tmp, "database.db")
    shutil.copy(os.path.join(folder, "database.db"), db)
    before = stored_poses(db)
    res = certify_project(db, workers=workers, log_every_s=math.inf)
    after = stored_poses(db)
    rows = []
    for c in read_certificates(db):
        if c.get("written_pose") is None:
            continue
        key = (c["image_name1"], c["image_name2"])
        if key not in G or c["pair_id"] not in before:
            continue
        Rg, tg = G[key]
        poses = {"linf": _pose(c, "q", "t"), "refined": _pose(c, "rq", "rt"), "colmap": before[c["pair_id"]],
                 "database": after.get(c["pair_id"])}
        r: Dict[str, Any] = {"pair": f"{key[0]} {key[1]}", "written_pose": c["written_pose"],
                             "certified": bool(c["geometry_certified"]), "inliers": c["num_used"]}
        for k, p in poses.items():
            r[k] = None if p is None else (rot_err_deg(p[0], Rg), dir_err_deg(p[0], p[1], Rg, tg))
        cr, dr = r["colmap"], r["database"]
        r["worse"] = bool(dr is not None and any(dr[i] - cr[i] > max(WORSE_ABS_DEG, WORSE_REL * cr[i]) for i in (0, 1)))
        rows.append(r)
    secs = [r.seconds for r in res.results]
    ref = [r.refine_seconds for r in res.results if r.refined is not None]
    out = {"project": Path(folder).name, "pairs": len(res.results), "passed": len(rows), "wall_s": res.elapsed_s,
           "pair_seconds": float(sum(secs)), "refine_seconds": float(sum(ref)),
           "refine_ms_median": 1e3 * float(np.median(ref)) if ref else math.nan,
           "refine_ms_max": 1e3 * float(max(ref)) if ref else math.nan,
           "written": sum(1 for r in rows if r["written_pose"] in ("refined", "linf")),
           "kept_certified": sum(1 for r in rows if r["written_pose"] == "colmap"),
           "kept_not_certified": sum(1 for r in rows if r["written_pose"] == "colmap_outside_region"),
           "worse": sum(1 for r in rows if r["worse"]), "rows": rows, "db": db, "tmp": tmp}
    for k in ("linf", "refined", "colmap", "database"):
        v = np.array([r[k] for r in rows if r[k] is not None], float).reshape(-1, 2)
        out[k] = [float(x) for x in np.median(v, axis=0)] if v.size else [math.nan, math.nan]
    return out


def model_errors(rec_dir: str, gt: dict) -> Tuple[float, float, int]:
    """Median relative-rotation and baseline-direction errors (degrees) over every image pair of a model."""
    import pycolmap
    rec = pycolmap.Reconstruction(rec_dir)
    imgs = {im.name: im.cam_from_world() for im in rec.images.values() if im.has_pose}
    names = sorted(set(imgs) & set(gt["images"]))
    re, te = [], []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            P = imgs[b] * imgs[a].inverse()
            Ra, ta = np.asarray(gt["images"][a]["R_cam_from_world"]), np.asarray(gt["images"][a]["t_cam_from_world"])
            Rb, tb = np.asarray(gt["images"][b]["R_cam_from_world"]), np.asarray(gt["images"][b]["t_cam_from_world"])
            Rg, tg = Rb @ Ra.T, tb - Rb @ Ra.T @ ta
            R = np.asarray(P.rotation.matrix())
            re.append(rot_err_deg(R, Rg))
            te.append(dir_err_deg(R, np.asarray(P.translation), Rg, tg))
    return float(np.median(re)), float(np.median(te)), len(names)


def global_mapping(db: str, out_dir: str) -> Optional[str]:
    import pycolmap
    os.makedirs(out_dir, exist_ok=True)
    recs = pycolmap.global_mapping(database_path=db, image_path=out_dir, output_path=out_dir)
    if not recs:
        return None
    best = max(recs.values(), key=lambda r: r.num_reg_images())
    d = os.path.join(out_dir, "best")
    os.makedirs(d, exist_ok=True)
    best.write(d)
    return d


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="*")
    ap.add_argument("--global-mapping", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json")
    args = ap.parse_args()
    work = tempfile.mkdtemp(prefix="certinit-gtp-")
    folders = list(args.folders)
    if not folders:
        subprocess.run(["tar", "xJf", str(SHARED / "data" / "gt-projects.tar.xz"), "-C", work], check=True)
        folders = [str(p.parent) for p in sorted(Path(work).glob("*/gt.json"))]
    results = []
    print("median rotation / baseline-direction error against the ground truth (degrees), pairs the write "
          "policy passed")
    print(f"{'project':<24}{'passed':>7}{'wrote':>6}{'kept':>5}{'kept*':>6}{'L∞ pose':>15}{'refined':>15}"
          f"{'COLMAP':>15}{'database':>15}{'worse':>6}")
    for f in folders:
        r = evaluate(f, args.workers)

        def two(v):
            return f"{v[0]:7.3f}/{v[1]:.3f}"
        print(f"{r['project']:<24}{r['passed']:>7}{r['written']:>6}{r['kept_certified']:>5}"
              f"{r['kept_not_certified']:>6}{two(r['linf']):>15}{two(r['refined']):>15}{two(r['colmap']):>15}"
              f"{two(r['database']):>15}{r['worse']:>6}", flush=True)
        print(f"  time: {r['wall_s']:.1f} s wall, {r['pair_seconds']:.1f} s in pairs, of which the refinement "
              f"{r['refine_seconds']:.1f} s (median {r['refine_ms_median']:.0f} ms, max {r['refine_ms_max']:.0f} ms "
              "a pair)")
        for row in r["rows"]:
            if row["worse"]:
                print(f"  worse: {row['pair']} ({row['written_pose']}): database {row['database']}, "
                      f"COLMAP {row['colmap']}")
        if args.global_mapping:
            gt = json.load(open(os.path.join(f, "gt.json"), encoding="utf-8"))
            orig = os.path.join(r["tmp"], "colmap.db")
            shutil.copy(os.path.join(f, "database.db"), orig)
            for label, db in (("COLMAP's database", orig), ("certified database", r["db"])):
                d = global_mapping(db, os.path.join(r["tmp"], "gm-" + label.split()[0].strip("'s")))
                if d is None:
                    print(f"  global mapping on {label}: no model")
                    continue
                rot, tra, n = model_errors(d, gt)
                r.setdefault("global_mapping", {})[label] = {"rotation_deg": rot, "baseline_deg": tra, "images": n}
                print(f"  global mapping on {label}: {n} images, median pairwise rotation error {rot:.3f}°, "
                      f"baseline direction {tra:.3f}°", flush=True)
        shutil.rmtree(r.pop("tmp"), ignore_errors=True)
        r.pop("db")
        results.append(r)
    print("kept = COLMAP's row kept, certified (inside the region, fits as well); kept* = kept, not certified "
          "(COLMAP's fits better but lies outside the region); worse = rows after certify worse than COLMAP's by "
          f"more than max({WORSE_ABS_DEG}°, {100 * WORSE_REL:.0f} %) in rotation or baseline direction")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(results, fh, indent=2)
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
