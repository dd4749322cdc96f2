#!/usr/bin/env python
"""Does leaving the INCONSISTENT pairs out help the model? (issue 29; not a test)

For each project: a copy of the database is certified with the CLI's defaults, then ``certinit.reconstruct`` maps it
twice with the same mapper, once with every verified pair and once with ``drop="inconsistent"`` (the pairs whose
certificate is INCONSISTENT stored as DEGENERATE on a temporary copy). Each model is compared, alignment-free,
with a reference: the median over every image pair of the relative-rotation and baseline-direction errors
(degrees), and the images registered. References: the ground truth of the shared fountain project (``gt.json``);
for the three real projects their own ``sparse/0`` (COLMAP's incremental model of the same database: a reference,
not the truth).

Usage: python benchmarks/drop_inconsistent.py [--mapper global|incremental] [--json FILE]
       (the shared projects, unpacked into a temporary directory beside nothing the user owns)
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any, Dict

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
sys.path.insert(0, str(ROOT / "benchmarks"))

from gt_accuracy import model_errors  # noqa: E402


def reference_from_model(model_dir: str) -> Dict[str, Any]:
    """A ``gt.json``-like dict (``images`` -> R/t cam_from_world) of a COLMAP model."""
    import numpy as np
    import pycolmap
    rec = pycolmap.Reconstruction(model_dir)
    out: Dict[str, Any] = {"images": {}}
    for im in rec.images.values():
        if im.has_pose:
            T = im.cam_from_world()
            out["images"][im.name] = {"R_cam_from_world": np.asarray(T.rotation.matrix()).tolist(),
                                      "t_cam_from_world": np.asarray(T.translation).tolist()}
    return out


def run(folder: Path, mapper: str, work: Path) -> Dict[str, Any]:
    import pycolmap

    from certinit.colmap.writer import read_certificates
    from certinit.runner.project import certify_project
    from certinit.reconstruct import reconstruct

    pycolmap.logging.minloglevel = 2
    gt_file = folder / "gt.json"
    ref = json.loads(gt_file.read_text()) if gt_file.exists() else reference_from_model(str(folder / "sparse" / "0"))
    db = work / f"{folder.name}.db"
    shutil.copyfile(folder / "database.db", db)
    certify_project(str(db), workers=2, log_every_s=math.inf)
    rows = read_certificates(str(db))
    out: Dict[str, Any] = {"project": folder.name, "reference": "ground truth" if gt_file.exists() else "sparse/0",
                           "pairs": len(rows), "inconsistent": sum(r["status"] == "INCONSISTENT" for r in rows)}
    (work / "images").mkdir(exist_ok=True)
    for label, drop in (("all pairs", None), ("INCONSISTENT dropped", "inconsistent")):
        o = work / f"{folder.name}-{mapper}-{drop}"
        opts = pycolmap.GlobalPipelineOptions() if mapper == "global" else pycolmap.IncrementalPipelineOptions()
        if mapper == "incremental":
            opts.extract_colors = False
        res = reconstruct(str(db), str(work / "images"), str(o), options=opts, mapper=mapper, drop=drop)
        best = res.best
        d = o / "best"
        d.mkdir(exist_ok=True)
        best.write(str(d))
        rot, base, n = model_errors(str(d), ref)
        out[label] = {"dropped": res.dropped or 0, "registered": res.num_registered, "images": res.num_images,
                      "rotation_deg_median": rot, "baseline_deg_median": base, "pairs_compared_images": n}
    return out


def synthetic(work: Path, mapper: str, *, seed: int, pairs_bad: int, fraction: float) -> Dict[str, Any]:
    """``pycolmap.synthesize_dataset`` (10 frames, 300 points, exact poses stored), then ``pairs_bad`` verified pairs
    corrupted: ``fraction`` of their inlier matches re-paired at random (1.0: a wholly mismatched pair, its stored
    pose also replaced by a random one, as a repeated-structure mismatch would give); the truth is the synthetic
    model."""
    import numpy as np
    import pycolmap
    from scipy.spatial.transform import Rotation

    from certinit.colmap.writer import read_certificates
    from certinit.runner.project import certify_project
    from certinit.reconstruct import reconstruct

    pycolmap.logging.minloglevel = 2
    d = work / f"synth-{seed}-{pairs_bad}-{fraction:g}"
    d.mkdir()
    db = str(d / "database.db")
    so = pycolmap.SyntheticDatasetOptions()
    so.num_rigs, so.num_cameras_per_rig, so.num_frames_per_rig, so.num_points3D = 1, 1, 10, 300
    so.camera_has_prior_focal_length = True
    so.two_view_geometry_has_relative_pose = True
    pycolmap.set_random_seed(seed)
    with pycolmap.Database.open(db) as dbh:
        gt = pycolmap.synthesize_dataset(so, dbh)
    ref: Dict[str, Any] = {"images": {}}
    for im in gt.images.values():
        T = im.cam_from_world()
        ref["images"][im.name] = {"R_cam_from_world": np.asarray(T.rotation.matrix()).tolist(),
                                  "t_cam_from_world": np.asarray(T.translation).tolist()}
    rng = np.random.default_rng(seed)
    with pycolmap.Database.open(db) as dbh:
        ids, tvgs = dbh.read_two_view_geometries()
        for k in rng.choice(len(ids), size=pairs_bad, replace=False):
            g = tvgs[int(k)]
            m = np.array(g.inlier_matches, np.uint32)
            bad = rng.random(len(m)) < fraction
            m[bad, 1] = rng.permutation(m[bad, 1])
            g.inlier_matches = m
            if fraction >= 1.0:
                g.cam2_from_cam1 = pycolmap.Rigid3d(pycolmap.Rotation3d(Rotation.random(random_state=seed + int(k))
                                                                        .as_quat()), rng.normal(size=3))
            i1, i2 = pycolmap.pair_id_to_image_pair(ids[int(k)])
            dbh.update_two_view_geometry(i1, i2, g)
    certify_project(db, workers=2, log_every_s=math.inf)
    rows = read_certificates(db)
    out: Dict[str, Any] = {"project": f"synthetic seed {seed}, {pairs_bad} pairs {fraction:.0%} mismatched",
                           "reference": "ground truth", "pairs": len(rows),
                           "inconsistent": sum(r["status"] == "INCONSISTENT" for r in rows)}
    (d / "images").mkdir()
    for label, drop in (("all pairs", None), ("INCONSISTENT dropped", "inconsistent")):
        o = d / f"out-{drop}"
        opts = pycolmap.GlobalPipelineOptions() if mapper == "global" else pycolmap.IncrementalPipelineOptions()
        res = reconstruct(db, str(d / "images"), str(o), options=opts, mapper=mapper, drop=drop)
        bd = o / "best"
        bd.mkdir(exist_ok=True)
        res.best.write(str(bd))
        rot, base, n = model_errors(str(bd), ref)
        out[label] = {"dropped": res.dropped or 0, "registered": res.num_registered, "images": res.num_images,
                      "rotation_deg_median": rot, "baseline_deg_median": base, "pairs_compared_images": n}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mapper", choices=["global", "incremental"], default="global")
    ap.add_argument("--json")
    ap.add_argument("--synthetic", action="store_true",
                    help="synthetic datasets with mismatched pairs injected, instead of the shared projects")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="certinit-drop-bench-"))
    try:
        for name in () if args.synthetic else ("real-projects.tar.xz", "gt-projects.tar.xz"):
            subprocess.run(["tar", "xJf", str(SHARED / name), "-C", str(work)], check=True)
        results = []
        cases = [("project", f) for f in sorted(p.parent for p in work.glob("*/database.db"))]
        if args.synthetic:
            cases = [("synthetic", (seed, nb, fr)) for seed in (1, 2) for nb, fr in ((3, 1.0), (6, 0.15))]
        for kind, case in cases:
            r = run(case, args.mapper, work) if kind == "project" else synthetic(
                work, args.mapper, seed=case[0], pairs_bad=case[1], fraction=case[2])
            results.append(r)
            a, b = r["all pairs"], r["INCONSISTENT dropped"]
            print(f"{r['project']:<44} {r['inconsistent']:>2}/{r['pairs']:<3} INCONSISTENT; {args.mapper}, vs "
                  f"{r['reference']}: all pairs {a['registered']}/{a['images']} img, "
                  f"rot {a['rotation_deg_median']:.3g}° base {a['baseline_deg_median']:.3g}°; "
                  f"dropped {b['dropped']}: {b['registered']}/{b['images']} img, "
                  f"rot {b['rotation_deg_median']:.3g}° base {b['baseline_deg_median']:.3g}°", flush=True)
        if args.json:
            Path(args.json).write_text(json.dumps(results, indent=1))
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
