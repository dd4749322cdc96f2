#!/usr/bin/env python
"""What the written pose's refinement costs on whole projects (issue 28; not a test).

Each project (the three of ``../shared/data/real-projects.tar.xz`` and the fountain of ``gt-projects.tar.xz``) is
certified as ``certinit certify --dry-run`` does (default settings, 2 workers), with the refinement on and off,
alternated ``--rounds`` times in one run; printed: the median wall times, their ratio, the pairs refined and the
refinement's own seconds (summed over pairs).

Usage: python benchmarks/refine_cost.py [--rounds 3] [--project DIR ...]
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"


def run(db: str, refine: bool) -> tuple:
    from certinit.runner.pair import CertifySettings
    from certinit.runner.project import certify_project
    t0 = time.perf_counter()
    res = certify_project(db, settings=CertifySettings(refine=refine), workers=2, dry_run=True, log_every_s=math.inf)
    wall = time.perf_counter() - t0
    refined = [r for r in res.results if r.refined is not None]
    return wall, len(refined), sum(r.refine_seconds for r in refined), len(res.results)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--project", action="append", default=[])
    args = ap.parse_args()
    work = tempfile.mkdtemp(prefix="certinit-refcost-")
    projects = []
    if not args.project:
        for tar in ("real-projects.tar.xz", "gt-projects.tar.xz"):
            subprocess.run(["tar", "xJf", str(SHARED / "data" / tar), "-C", work], check=True)
        projects = [(p.parent.name, str(p)) for p in sorted(Path(work).glob("*/database.db"))]
    else:
        projects = [(Path(d).name, os.path.join(d, "database.db")) for d in args.project]
    print(f"{'project':<24}{'pairs':>6}{'refined':>8}{'off s':>8}{'on s':>8}{'ratio':>7}{'refine s':>10}")
    for name, db in projects:
        run(db, False)  # warm-up: caches and the refinement's imports (scipy.optimize, scipy.stats), not timed
        run(db, True)
        off, on, secs = [], [], []
        n = npairs = 0
        for _ in range(args.rounds):
            off.append(run(db, False)[0])
            w, n, s, npairs = run(db, True)
            on.append(w)
            secs.append(s)
        mo, mn = statistics.median(off), statistics.median(on)
        print(f"{name:<24}{npairs:>6}{n:>8}{mo:>8.2f}{mn:>8.2f}{mn / mo:>7.2f}{statistics.median(secs):>10.2f}",
              flush=True)
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
