"""Audit benchmark: `certinit audit` on a generated COLMAP model of ≥ 30 images.

Not a test. Builds a project with pycolmap.synthesize_dataset (SIMPLE_RADIAL cameras with a focal prior,
0.5 px keypoint noise), reconstructs it with pycolmap.incremental_mapping, then audits every registered pair
image, and the pairs of consecutive frames (k, k+1) by default, at the default 1 % gap (2 items in flight, 1
engine thread each). In these generated projects every image sees every point, so all n(n−1)/2 pairs overlap;
`--all-pairs` audits them all (435 pairs for 30 images: about 4 minutes here), otherwise the full audit time
is extrapolated from the mean time per pair. Prints time per pair and per image, the share that reached the
gap, the ratio model error / LB, and the summary buckets; also the time COLMAP's mapper took, for scale.

    python benchmarks/audit.py                 # 30 images, 400 points, 29 consecutive pairs + 30 images
    python benchmarks/audit.py --all-pairs
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests"))

from reconstruct_helpers import synth_project  # noqa: E402


def main() -> None:
    import pycolmap

    from certinit.audit import AuditSettings, audit_reconstruction

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--points", type=int, default=400)
    ap.add_argument("--gap-tol", type=float, default=0.01)
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--all-pairs", action="store_true")
    args = ap.parse_args()
    pycolmap.logging.minloglevel = 2
    with tempfile.TemporaryDirectory() as tmp:
        proj = os.path.join(tmp, "p")
        db, _ = synth_project(proj, frames=args.frames, points=args.points, noise_px=0.5, seed=1, write_gt=False)
        os.makedirs(os.path.join(proj, "images"), exist_ok=True)
        opts = pycolmap.IncrementalPipelineOptions()
        opts.extract_colors = False
        opts.random_seed = 0
        t0 = time.perf_counter()
        recs = pycolmap.incremental_mapping(db, os.path.join(proj, "images"), os.path.join(proj, "sparse"), opts)
        t_map = time.perf_counter() - t0
        rec = recs[0]
        model = os.path.join(proj, "sparse", "0")
        print(f"model: {rec.num_reg_images()} images, {rec.num_points3D()} points, "
              f"{rec.compute_mean_observations_per_reg_image():.0f} observations per image; "
              f"pycolmap incremental mapping {t_map:.1f} s")
        settings = AuditSettings(gap_tol=args.gap_tol, time_limit_s=args.time_limit)
        t0 = time.perf_counter()
        names = sorted(img.name for img in rec.images.values())
        pairs = None if args.all_pairs else ", ".join(f"{a} {b}" for a, b in zip(names, names[1:]))
        res = audit_reconstruction(db, model, pairs=pairs, settings=settings, workers=2, threads=1)
        total = time.perf_counter() - t0
    print(f"audit (gap {100 * args.gap_tol:g} %, 2 workers x 1 thread): {total:.1f} s for "
          f"{len(res.pairs)} pairs and {len(res.images)} images")
    head = (f"{'kind':<6} {'items':>6} {'reached gap':>11} {'s/item mean':>11} {'s/item max':>10} {'used mean':>9} "
            f"{'ratio median':>12} {'ratio max':>9}")
    print(head)
    print("-" * len(head))
    for kind, items in (("pair", res.pairs), ("image", res.images)):
        done = [x for x in items if x.status not in ("SKIPPED", "FAILED")]
        if not done:
            continue
        secs = np.array([x.seconds for x in done])
        ratios = np.array([x.ratio for x in done if getattr(x, "ratio", None) is not None])
        ratio_median = np.median(ratios) if len(ratios) else float("nan")
        ratio_max = ratios.max() if len(ratios) else float("nan")
        print(f"{kind:<6} {len(done):6d} {sum(x.status == 'OPTIMAL' for x in done):11d} {secs.mean():11.2f} "
              f"{secs.max():10.2f} {np.mean([x.num_used for x in done]):9.0f} "
              f"{ratio_median:12.3f} {ratio_max:9.3f}")
    s = res.summary()
    print("buckets:", {k: v for k, v in s["counts"].items()})
    n = len(names)
    done_pairs = [x for x in res.pairs if x.status not in ("SKIPPED", "FAILED")]
    if done_pairs and not args.all_pairs:
        per_pair = float(np.mean([x.seconds for x in done_pairs]))
        per_image = float(np.mean([x.seconds for x in res.images])) if res.images else 0.0
        full = (n * (n - 1) / 2 * per_pair + n * per_image) / 2
        print(f"extrapolated full audit ({n * (n - 1) // 2} pairs + {n} images, 2 workers): {full / 60:.0f} min")


if __name__ == "__main__":
    main()
