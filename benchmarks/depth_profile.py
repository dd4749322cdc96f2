#!/usr/bin/env python
"""Where a real project's search time goes: per subdivision depth and per final status (not a test).

Every verified pair (≥ 15 correspondences) of a project is certified with the CLI's settings (τ = 4 px, region
factor 1.5, stop at a witness; ``certify_correspondences``), one engine thread. Printed: per status, the pairs, their
CPU time and cubes; then, for the pairs of the chosen statuses, per depth (half-side of the angle-axis cubes): cubes
tested, pruned by the LP, the lazy rounds and the coupled test, survivors (with the cubes kept untested), wall time,
and the correspondences a pruned and a tested surviving cube examined on average.

``--ablation JSON`` passes engine switches (``certify_relative_pose(_ablation=...)``; each is sound, only the work
changes), e.g. ``'{"coupled_half_cap": 0.06}'``, to see what a change does per depth before building it in.

Usage:  python benchmarks/depth_profile.py [--project sacre_coeur | --project DIR] [--status INCONSISTENT,OPTIMAL]
                                           [--ablation JSON]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
import time
from collections import defaultdict
from pathlib import Path

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
SHARED_PROJECTS = ("kermit", "bundler_et", "sacre_coeur")


def database_path(project: str) -> str:
    """`project` as a folder with database.db, else one of the shared projects (unpacked into a temporary folder)."""
    if (Path(project) / "database.db").is_file():
        return str(Path(project) / "database.db")
    if project not in SHARED_PROJECTS:
        raise SystemExit(f"{project}: neither a folder with database.db nor one of {', '.join(SHARED_PROJECTS)}")
    work = tempfile.mkdtemp(prefix="certinit-depth-")
    subprocess.run(["tar", "xJf", str(SHARED / "data" / "real-projects.tar.xz"), "-C", work], check=True)
    return str(Path(work) / project / "database.db")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--project", default="sacre_coeur", help="a shared project's name or a folder with database.db")
    ap.add_argument("--status", default="INCONSISTENT,OPTIMAL,AMBIGUOUS",
                    help="comma-separated final statuses whose pairs the per-depth table sums")
    ap.add_argument("--ablation", default="{}", help="engine switches as JSON (see the module's doc)")
    args = ap.parse_args()

    import certinit.relative_pose as relative_pose
    from certinit.colmap.reader import BearingCache, pair_correspondences, read_project
    from certinit.runner.pair import CertifySettings, certify_correspondences, pair_focal_px

    ablation = json.loads(args.ablation)
    if ablation:
        plain = relative_pose.certify_with_settings

        def with_ablation(*a, **k):
            return plain(*a, **k, _ablation=ablation)

        # certify_correspondences certifies through it, looked up in its module at each call.
        relative_pose.certify_with_settings = with_ablation  # type: ignore[assignment]

    wanted = set(args.status.split(","))
    project = read_project(database_path(args.project))
    cache = BearingCache(project)
    settings = CertifySettings(time_limit_s=60.0)
    per_status: dict = defaultdict(lambda: [0, 0.0, 0])
    # half-side → tested, pruned by LP / lazy / coupled, survived, seconds, examined (pruned), examined (kept),
    # kept without a test (coarse depths split untested: in `survived`, not in `tested`)
    per_depth: dict = defaultdict(lambda: [0, 0, 0, 0, 0, 0.0, 0, 0, 0])
    for pid in sorted(project.geometries):
        pc = pair_correspondences(project, pid, cache)
        if pc.error is not None or pc.num_used < 15:
            continue
        focal = pair_focal_px(project, pc.image_id1, pc.image_id2)
        t0 = time.process_time()
        cert = certify_correspondences(pc, settings, focal_px=focal, threads=1)
        status = cert.status.name
        row = per_status[status]
        row[0] += 1
        row[1] += time.process_time() - t0
        row[2] += cert.stats.cubes_tested
        if status not in wanted:
            continue
        for ph in cert.stats.phases:
            d = per_depth[round(ph.half_side_rad, 9)]
            for k, v in enumerate((ph.tested, ph.pruned_lp, ph.pruned_lazy, ph.pruned_coupled, ph.survived,
                                   ph.seconds, ph.examined_pruned, ph.examined_feasible, ph.split_untested)):
                d[k] += v
    print(f"{'status':<14}{'pairs':>6}{'CPU s':>9}{'cubes':>11}")
    for status, (n, cpu, cubes) in sorted(per_status.items()):
        print(f"{status:<14}{n:>6}{cpu:>9.2f}{cubes:>11}")
    print(f"\nper depth, pairs ending {', '.join(sorted(wanted))}:")
    print(f"{'half-side':>10}{'tested':>10}{'LP':>9}{'lazy':>7}{'coupled':>9}{'survived':>10}{'s':>8}"
          f"{'ex/pruned':>11}{'ex/kept':>9}")
    for half in sorted(per_depth, reverse=True):
        tested, lp, lazy, coupled, survived, secs, ex_p, ex_k, untested = per_depth[half]
        pruned = lp + lazy + coupled
        print(f"{half:>10.6f}{tested:>10}{lp:>9}{lazy:>7}{coupled:>9}{survived:>10}{secs:>8.2f}"
              f"{ex_p / max(pruned, 1):>11.1f}{ex_k / max(survived - untested, 1):>9.1f}")


if __name__ == "__main__":
    main()
