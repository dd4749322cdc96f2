"""Two builds of certinit side by side: cubes, statuses and CPU time per pair, runs alternated.

This machine's speed drifts by 15–20 % within an hour, so a change is measured against a base build in one run,
the two builds taking turns (base, new, base, new, ...), each in its own process on one thread. The base is any
folder holding a `certinit/` package with its `_core` (e.g. a `git worktree` of the base commit, built with
`cargo build --release --features python` and its `lib_core.so` copied to `certinit/_core.abi3.so`).

Sets:
  real  every pair of the three shared real projects (../shared/data) with at least 15 correspondences, certified
        with the CLI's settings (`certinit certify`: τ = 4 px, region, stop when ambiguous; 60 s);
  hard  benchmarks/hard_geometry.py's families at N = 15, 50, 200, seeds 0 and 1, forced 1 % gap, region off, 10 s;
  table benchmarks/relpose.py's problems (its full table), default mode, 1 % gap, 30 s, each run three times (the
        smallest CPU kept: most take well under a second).

CPU is summed over the cases, each case's smallest of the rounds (a slow spell of the machine then spoils one case
of a round, not the round's sum). The builds run in turn: running both at once, one core each, made two copies of
one build differ by 12 % (the two cores are not alike).

Bounds: every case records its upper and lower bound; the summary counts the cases where the two builds' intervals
[LB, UB] do not overlap (both are proven bounds of the same optimum, so they must; the real set's INCONSISTENT pairs
prove LB ≥ τ in both, which overlaps too).

Switches: `--base-ablation` / `--new-ablation` take a JSON object of `_ablation` keys (benchmark-only switches of
certify_relative_pose, e.g. '{"curvature_polarisation": "plain"}') for that side's every certificate, so two settings
of one build can be timed in turn as two builds are (then pass the same folder as --base and --new).

Usage:  python benchmarks/paired_builds.py --base DIR [--new DIR] [--set real|hard|table] [--rounds 2] [--only FAMILY]
                                         [--json FILE] [--base-ablation JSON] [--new-ablation JSON]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Optional

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"


def _real_cases(work: str):
    from certinit.colmap.reader import BearingCache, pair_correspondences, read_project
    from certinit.runner.pair import pair_focal_px

    for name in ("kermit", "bundler_et", "sacre_coeur"):
        p = read_project(os.path.join(work, name, "database.db"))
        cache = BearingCache(p)
        for pid in sorted(p.geometries):
            pc = pair_correspondences(p, pid, cache)
            if pc.error is None and pc.num_used >= 15:
                yield f"{name}/{pid}", pc, pair_focal_px(p, pc.image_id1, pc.image_id2)


def _worker(args) -> None:
    """Certify every case of the set with the build on sys.path; one JSON line per case."""
    import functools

    import certinit
    import certinit.relative_pose

    ablation = json.loads(args.ablation) if args.ablation else None
    if ablation:
        # certify_correspondences imports certify_relative_pose from the module at each call: patched there
        patched = functools.partial(certinit.relative_pose.certify_relative_pose, _ablation=ablation)
        certinit.relative_pose.certify_relative_pose = patched  # type: ignore[assignment]
        certinit.certify_relative_pose = patched  # type: ignore[assignment]

    def record(case: str, cpu: float, c) -> str:
        return json.dumps({"case": case, "cpu": cpu, "cubes": c.stats.cubes_tested, "status": c.status.name,
                           "ub": c.upper_bound_rad, "lb": c.lower_bound_rad})

    if args.set == "real":
        from certinit.runner.pair import CertifySettings, certify_correspondences

        settings = CertifySettings(time_limit_s=60.0)
        for key, pc, f in _real_cases(args.work):
            t0 = time.process_time()
            c = certify_correspondences(pc, settings, focal_px=f, threads=1)
            print(record(key, time.process_time() - t0, c), flush=True)
    elif args.set == "table":
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from relpose import problems

        for name, p in problems(quick=False):
            best, c = float("inf"), None
            for _ in range(3):
                t0 = time.process_time()
                c = certinit.certify_relative_pose(p.rays1, p.rays2, gap_tol=0.01, time_limit_s=30.0, threads=1)
                best = min(best, time.process_time() - t0)
            print(record(f"table/{name}", best, c), flush=True)
    else:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from hard_geometry import F_PX, FAMILIES
        from certinit.synthetic import make_problem

        for fam, (kind, kw) in FAMILIES.items():
            if args.only and args.only not in fam:
                continue
            for n in (15, 50, 200):
                for seed in (0, 1):
                    p = make_problem(kind, n, seed=seed, focal_px=F_PX, noise_px=0.5, **kw)
                    t0 = time.process_time()
                    c = certinit.certify_relative_pose(p.rays1, p.rays2, gap_tol=0.01, time_limit_s=10.0,
                                                       region_factor=0.0, threads=1)
                    print(record(f"{fam}/{n}/{seed}", time.process_time() - t0, c), flush=True)


def _run(build: str, args, work: str, ablation: Optional[str] = None) -> dict:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    env["PYTHONPATH"] = os.pathsep.join([build] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    cmd = [sys.executable, __file__, "--worker", "--set", args.set, "--work", work]
    if args.only:
        cmd += ["--only", args.only]
    if ablation:
        cmd += ["--ablation", ablation]
    # Run outside the repository so that `build` (not the checkout) provides certinit.
    out = subprocess.run(cmd, env=env, cwd=tempfile.gettempdir(), check=True, capture_output=True, text=True).stdout
    return {r["case"]: r for r in map(json.loads, out.splitlines())}


def _apart(a: dict, b: dict) -> bool:
    """The two builds' proven intervals [LB, UB] of one case do not overlap (beyond a relative 1e-9)."""
    if "ub" not in a or "ub" not in b:
        return False
    tol = 1e-9 * max(abs(a["ub"]), abs(b["ub"]), 1e-12)
    return a["lb"] > b["ub"] + tol or b["lb"] > a["ub"] + tol


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", help="folder holding the base build's certinit/ package")
    ap.add_argument("--new", default=str(ROOT), help="folder holding the new build's certinit/ (default: this repo)")
    ap.add_argument("--set", choices=("real", "hard", "table"), default="real")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--only", help="hard set: families whose name contains this")
    ap.add_argument("--json", help="write every round's per-case records (cpu, cubes, status) to this file")
    ap.add_argument("--base-ablation", help="JSON object of _ablation switches for the base side")
    ap.add_argument("--new-ablation", help="JSON object of _ablation switches for the new side")
    ap.add_argument("--ablation", help=argparse.SUPPRESS)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--work", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        _worker(args)
        return
    if not args.base:
        ap.error("--base is required")
    work = tempfile.mkdtemp(prefix="certinit-paired-")
    if args.set == "real":
        subprocess.run(["tar", "xJf", str(SHARED / "data" / "real-projects.tar.xz"), "-C", work], check=True)
    runs: dict = {"base": [], "new": []}
    for k in range(args.rounds):
        for name in ("base", "new"):
            r = _run(getattr(args, name), args, work, getattr(args, f"{name}_ablation"))
            runs[name].append(r)
            print(f"round {k + 1} {name}: {sum(c['cpu'] for c in r.values()):.2f} s CPU, "
                  f"{sum(c['cubes'] for c in r.values())} cubes", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(runs, indent=1))
    cases = list(runs["base"][0])
    groups: dict = {}
    for case in cases:
        groups.setdefault(case if args.set == "table" else case.rsplit("/", 2 if args.set == "hard" else 1)[0],
                          []).append(case)
    w = max(16, max(len(g) for g in groups) + 2)
    print(f"\n{'group':<{w}}{'cases':>6}{'base cubes':>12}{'new cubes':>12}{'ratio':>7}"
          f"{'base CPU s':>12}{'new CPU s':>11}{'ratio':>7}  status changes")
    for g, cs in list(groups.items()) + [("all", cases)]:
        cubes = [sum(runs[b][0][c]["cubes"] for c in cs) for b in ("base", "new")]
        cpu = [sum(min(r[c]["cpu"] for r in runs[b]) for c in cs) for b in ("base", "new")]
        changed = [f"{c}: {runs['base'][0][c]['status']} → {runs['new'][0][c]['status']}" for c in cs
                   if runs["base"][0][c]["status"] != runs["new"][0][c]["status"]]
        changed += [f"{c}: bounds apart" for c in cs if _apart(runs["base"][0][c], runs["new"][0][c])]
        print(f"{g:<{w}}{len(cs):>6}{cubes[0]:>12}{cubes[1]:>12}{cubes[1] / max(cubes[0], 1):>7.3f}"
              f"{cpu[0]:>12.2f}{cpu[1]:>11.2f}{cpu[1] / max(cpu[0], 1e-9):>7.3f}  {'; '.join(changed) or '-'}")
    print("\nCPU: per case the smallest of the rounds, summed (one thread); cubes from the first round.")


if __name__ == "__main__":
    main()
