#!/usr/bin/env python
"""The certified initial pair on real projects: what ``certinit reconstruct`` picks, how long choosing takes, and
what COLMAP's own initialisation picks (not a test; issue 32, "Use the numbers", item 3).

Projects: those of ``../shared/data/real-projects.tar.xz`` named with ``--projects`` (default kermit), unpacked into
a temporary directory; each database is copied, nothing is certified beforehand (every candidate is certified in
memory with the chooser's settings, ``CHOOSER_SETTINGS``: to the gap past a witness, extent stage 5 s). For each:

* COLMAP's own choice (``IncrementalMapper.find_initial_image_pair``, default mapper options) and its time;
* ``choose_initial_pair`` with the defaults of ``certinit reconstruct`` (10 candidates, 2 workers): its time, the
  pair, its proven extents, whether they are within 2° / 10°, and the ranking;
* ``certinit.reconstruct`` incremental from each initialisation (one model, one thread, seed 0): images registered,
  points, mean reprojection error, the initial pair's final pose against the project's reference model (sparse/0:
  rotation and baseline-direction difference, degrees), wall time.

Usage: python benchmarks/initial_pair.py [--projects kermit bundler_et] [--repeat 1] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"


def colmap_choice(db: str):
    import pycolmap
    opts = pycolmap.IncrementalPipelineOptions()
    t = time.perf_counter()
    with pycolmap.Database.open(db) as d:
        cache = pycolmap.DatabaseCache.create(d, pycolmap.DatabaseCacheOptions(min_num_matches=15))
        names = {int(i.image_id): i.name for i in d.read_all_images()}
    m = pycolmap.IncrementalMapper(cache)
    m.begin_reconstruction(pycolmap.Reconstruction())
    r = m.find_initial_image_pair(opts.get_mapper(), -1, -1)
    s = time.perf_counter() - t
    if r is None:
        return None, s
    (i, j), _ = r
    return (names[min(i, j)], names[max(i, j)]), s


def reference_pose_diff(ref_dir: Path, rec, name1: str, name2: str):
    """(rotation, baseline-direction) difference in degrees between the pair's relative pose in ``rec`` and in the
    reference model, or None."""
    import pycolmap
    from certinit.reconstruct import pose_difference_deg, relative_pose_in_model
    if not ref_dir.is_dir():
        return None
    ref = pycolmap.Reconstruction(str(ref_dir))

    def ids(r):
        by = {im.name: int(i) for i, im in r.images.items()}
        return by.get(name1), by.get(name2)

    a, b = relative_pose_in_model(ref, *ids(ref)), relative_pose_in_model(rec, *ids(rec))
    if a is None or b is None:
        return None
    return pose_difference_deg(b, a)


def one(project: Path, work: Path) -> dict:
    import pycolmap
    from certinit.reconstruct import NoInitialPairError, choose_initial_pair, reconstruct

    db = str(work / "database.db")
    shutil.copyfile(project / "database.db", db)
    images = work / "images"
    images.mkdir(exist_ok=True)
    out: dict = {"project": project.name}
    pair, s = colmap_choice(db)
    out["colmap_pair"], out["colmap_choose_s"] = pair, s
    t = time.perf_counter()
    try:
        ch = choose_initial_pair(db)
        out["choose_s"] = time.perf_counter() - t
        c = ch.pair
        out.update(pair=(c.name1, c.name2), rotation_extent_deg=c.rotation_extent_deg,
                   translation_extent_deg=c.translation_extent_deg, within=ch.within_thresholds,
                   ranking=[c.line() for c in ch.ranking])
    except NoInitialPairError as e:
        out["choose_s"] = time.perf_counter() - t
        out.update(pair=None, fallback=e.summary)
    for init in ("colmap", "certified"):
        o = pycolmap.IncrementalPipelineOptions()
        o.extract_colors, o.random_seed, o.num_threads, o.multiple_models = False, 0, 1, False
        res = reconstruct(db, images, work / f"out-{init}", options=o, init=init)
        b = res.best
        init_pair = out["pair"] if init == "certified" and out.get("pair") else out["colmap_pair"]
        diff = reference_pose_diff(project / "sparse" / "0", b, *init_pair) if b is not None and init_pair else None
        out[init] = dict(registered=res.num_registered, images=res.num_images,
                         points=None if b is None else int(b.num_points3D()),
                         reproj_px=None if b is None else float(b.compute_mean_reprojection_error()),
                         init_pair_vs_reference_deg=diff, seconds=res.timings.get("total"),
                         initialisation=res.initialisation)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--projects", nargs="+", default=["kermit"])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    import pycolmap
    pycolmap.logging.minloglevel = 2
    rows = []
    with tempfile.TemporaryDirectory(prefix="certinit-initpair-") as tmp:
        subprocess.run(["tar", "xJf", str(SHARED / "data" / "real-projects.tar.xz"), "-C", tmp, *args.projects],
                       check=True)
        for name in args.projects:
            for k in range(args.repeat):
                work = Path(tmp) / f"{name}-run{k}"
                work.mkdir()
                r = one(Path(tmp) / name, work)
                rows.append(r)
                print(f"{name}: COLMAP's own pair {r['colmap_pair']} ({r['colmap_choose_s']:.2f} s); certified "
                      + (f"{r['pair']} region {r['rotation_extent_deg']:.3f}° / {r['translation_extent_deg']:.2f}° "
                         f"({'within' if r['within'] else 'beyond'} 2°/10°)" if r.get("pair")
                         else f"none ({r['fallback']})") + f", chosen in {r['choose_s']:.1f} s")
                for init in ("colmap", "certified"):
                    m = r[init]
                    diff = m["init_pair_vs_reference_deg"]
                    print(f"  {init:9s}: {m['registered']}/{m['images']} registered, {m['points']} points, "
                          f"{m['reproj_px']:.3f} px, initial pair vs sparse/0 "
                          + ("-" if diff is None else f"{diff[0]:.3f}° / {diff[1]:.3f}°")
                          + f", {m['seconds']:.1f} s  [{m['initialisation']}]")
                for line in r.get("ranking", []):
                    print("    " + line)
                sys.stdout.flush()
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
