"""Two builds of certinit side by side: cubes, statuses and CPU time per pair, runs alternated.

This machine's speed drifts by 15–20 % within an hour, so a change is measured against a base build in one run,
the two builds taking turns (base, new, base, new, ...), each in its own process on one thread. The base is any
folder holding a `certinit/` package with its `_core` (e.g. a `git worktree` of the base commit, built with
`cargo build --release --features python` and its `lib_core.so` copied to `certinit/_core.abi3.so`).

Sets:
  real  every pair of the three shared real projects (../shared/data; with `--fountain` the ground-truth fountain
        too) with at least 15 correspondences, certified with the CLI's settings (`certinit certify`: τ = 4 px, to
        the gap, the extent stage with its 50 000 cubes; 60 s). `--extent-time-limit S` replaces the stage's 10 s
        clock (a loaded machine meets the clock before the cube budget, and then the two builds' extents differ by
        the load);
  hard  benchmarks/hard_geometry.py's families at N = 15, 50, 200, seeds 0 and 1, forced 1 % gap, region off, 10 s;
  table benchmarks/relpose.py's problems (its full table), default mode, 1 % gap, 30 s, each run three times (the
        smallest CPU kept: most take well under a second).

CPU is summed over the cases, each case's smallest of the rounds (a slow spell of the machine then spoils one case
of a round, not the round's sum). The builds run in turn: running both at once, one core each, made two copies of
one build differ by 12 % (the two cores are not alike).

Extents: every real case records its proven and achieved extents and whether its extent stage completed; the
summary counts the completed stages and gives the median proven / achieved extents of each build.

Bounds: every case records its upper and lower bound; the summary counts the cases where the two builds' intervals
[LB, UB] do not overlap (both are proven bounds of the same optimum, so they must; the real set's INCONSISTENT pairs
prove LB ≥ τ in both, which overlaps too).

Switches: `--base-ablation` / `--new-ablation` take a JSON object of `_ablation` keys (benchmark-only switches of
certify_relative_pose, e.g. '{"curvature_polarisation": "plain"}') for that side's every certificate, so two settings
of one build can be timed in turn as two builds are (then pass the same folder as --base and --new).

With `--interleave` (one build: --new, default this repository) the two sides' switches take turns case by case in
one process (base, new, then new, base, ... `--rounds` times per case): two builds of the same code differ by up to 10 %
on identical work (code layout, the machine's drift between processes), which this removes for a change of
switches.

Usage:  python benchmarks/paired_builds.py --base DIR [--new DIR] [--set real|hard|table] [--rounds 2] [--only FAMILY]
                                         [--json FILE] [--base-ablation JSON] [--new-ablation JSON]
        python benchmarks/paired_builds.py --interleave [--new DIR] --base-ablation JSON [--new-ablation JSON] ...
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import statistics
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

    names = [n for n in ("kermit", "bundler_et", "sacre_coeur", "strecha_fountain_p11")
             if os.path.exists(os.path.join(work, n, "database.db"))]
    for name in names:
        p = read_project(os.path.join(work, name, "database.db"))
        cache = BearingCache(p)
        for pid in sorted(p.geometries):
            pc = pair_correspondences(p, pid, cache)
            if pc.error is None and pc.num_used >= 15:
                yield f"{name}/{pid}", pc, pair_focal_px(p, pc.image_id1, pc.image_id2)


def _set_ablation(ablation: Optional[dict]) -> None:
    """Every certificate from here on with these `_ablation` switches (None: none). certify_relative_pose and the
    runner's certify_correspondences both certify through certify_with_settings, looked up in its module at each
    call."""
    import functools

    import certinit.relative_pose as rp

    original = getattr(rp, "_paired_original", rp.certify_with_settings)
    rp._paired_original = original  # type: ignore[attr-defined]
    rp.certify_with_settings = (functools.partial(original, _ablation=ablation)  # type: ignore[assignment]
                                if ablation else original)


def _cases(args):
    """(case, run) for every case of the set; run() certifies it once and returns (CPU seconds, certificate)."""
    import certinit.relative_pose as rp

    if args.set == "real":
        from certinit.runner.pair import CertifySettings, certify_correspondences

        settings = CertifySettings(time_limit_s=60.0)
        if args.extent_time_limit is not None:
            settings = dataclasses.replace(settings, extent_time_limit_s=args.extent_time_limit)
        for key, pc, f in _real_cases(args.work):
            def run(pc=pc, f=f):
                t0 = time.process_time()
                c = certify_correspondences(pc, settings, focal_px=f, threads=1)
                return time.process_time() - t0, c
            yield key, run
    elif args.set == "table":
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from relpose import problems

        for name, p in problems(quick=False):
            def run(p=p):
                best, c = float("inf"), None
                for _ in range(3):
                    t0 = time.process_time()
                    c = rp.certify_relative_pose(p.rays1, p.rays2, gap_tol=0.01, time_limit_s=30.0, threads=1)
                    best = min(best, time.process_time() - t0)
                return best, c
            yield f"table/{name}", run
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

                    def run(p=p):
                        t0 = time.process_time()
                        c = rp.certify_relative_pose(p.rays1, p.rays2, gap_tol=0.01, time_limit_s=10.0,
                                                     region_factor=0.0, threads=1)
                        return time.process_time() - t0, c
                    yield f"{fam}/{n}/{seed}", run


#: The certificate's extent fields a real case records (None where the stage did not run).
EXTENT_KEYS = ("rotation_extent_deg", "rotation_extent_achieved_deg", "translation_extent_deg",
               "translation_extent_achieved_deg", "extents_complete")


def _finite(x):
    """JSON-safe: NaN (no extent stage) as None."""
    return None if isinstance(x, float) and math.isnan(x) else x


def _extent_summary(recs: list) -> str:
    """'complete/with a stage, median rotation proven/achieved, baseline proven/achieved' of one build's cases."""
    staged = [r for r in recs if r.get("rotation_extent_achieved_deg") is not None]
    if not staged:
        return "-"
    med = {k: statistics.median(r[k] for r in staged) for k in EXTENT_KEYS[:4]}
    done = sum(bool(r["extents_complete"]) for r in staged)
    return (f"{done}/{len(staged)} {med['rotation_extent_deg']:.2f}/{med['rotation_extent_achieved_deg']:.2f} "
            f"{med['translation_extent_deg']:.2f}/{med['translation_extent_achieved_deg']:.2f}")


def _worker(args) -> None:
    """Certify every case of the set with the build on sys.path; one JSON line per case (with --interleave, per
    case, round and side: the sides' switches take turns case by case)."""

    def record(case: str, cpu: float, c, **extra) -> str:
        ext = {k: _finite(getattr(c, k, None)) for k in EXTENT_KEYS}
        return json.dumps({"case": case, "cpu": cpu, "cubes": c.stats.cubes_tested, "status": c.status.name,
                           "ub": c.upper_bound_rad, "lb": c.lower_bound_rad, **ext, **extra})

    if args.interleave:
        sides = [json.loads(a) if a else None for a in json.loads(args.interleave)]
        for key, run in _cases(args):
            for k in range(args.rounds):
                # the order turns every round: the second run of a case finds warm caches
                turns = list(zip(("base", "new"), sides))
                for side, ablation in turns if k % 2 == 0 else turns[::-1]:
                    _set_ablation(ablation)
                    cpu, c = run()
                    print(record(key, cpu, c, side=side, round=k), flush=True)
        return
    _set_ablation(json.loads(args.ablation) if args.ablation else None)
    for key, run in _cases(args):
        cpu, c = run()
        print(record(key, cpu, c), flush=True)


def _run(build: str, args, work: str, ablation: Optional[str] = None, interleave: bool = False) -> dict:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    env["PYTHONPATH"] = os.pathsep.join([build] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    cmd = [sys.executable, __file__, "--worker", "--set", args.set, "--work", work]
    if args.only:
        cmd += ["--only", args.only]
    if args.extent_time_limit is not None:
        cmd += ["--extent-time-limit", str(args.extent_time_limit)]
    if ablation:
        cmd += ["--ablation", ablation]
    if interleave:
        cmd += ["--interleave", "--rounds", str(args.rounds)]
    # Run outside the repository so that `build` (not the checkout) provides certinit.
    out = subprocess.run(cmd, env=env, cwd=tempfile.gettempdir(), check=True, capture_output=True, text=True).stdout
    recs = list(map(json.loads, out.splitlines()))
    if interleave:
        return {(r["case"], r["side"], r["round"]): r for r in recs}
    return {r["case"]: r for r in recs}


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
    ap.add_argument("--fountain", action="store_true", help="real set: the ground-truth fountain project too")
    ap.add_argument("--extent-time-limit", type=float, default=None,
                    help="real set: the extent stage's clock (s) instead of the default 10 s")
    ap.add_argument("--json", help="write every round's per-case records (cpu, cubes, status) to this file")
    ap.add_argument("--base-ablation", help="JSON object of _ablation switches for the base side")
    ap.add_argument("--new-ablation", help="JSON object of _ablation switches for the new side")
    ap.add_argument("--interleave", action="store_true",
                    help="one build (--new, default this repo), the two sides' --*-ablation switches taking turns "
                         "case by case in one process")
    ap.add_argument("--ablation", help=argparse.SUPPRESS)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--work", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        if args.interleave:
            args.interleave = args.ablation
        _worker(args)
        return
    if not args.base and not args.interleave:
        ap.error("--base is required")
    work = tempfile.mkdtemp(prefix="certinit-paired-")
    if args.set == "real":
        subprocess.run(["tar", "xJf", str(SHARED / "data" / "real-projects.tar.xz"), "-C", work], check=True)
        if args.fountain:
            subprocess.run(["tar", "xJf", str(SHARED / "data" / "gt-projects.tar.xz"), "-C", work], check=True)
    runs: dict = {"base": [], "new": []}
    if args.interleave:
        both = json.dumps([args.base_ablation, args.new_ablation])
        out = _run(args.new, args, work, both, interleave=True)
        runs = {side: [{c: r for (c, sd, rd), r in out.items() if sd == side and rd == k}
                       for k in range(args.rounds)] for side in ("base", "new")}
    for k in range(0 if args.interleave else args.rounds):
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
    if args.set == "real":
        print(f"\n{'group':<{w}}  extent stages complete/run, median rotation proven/achieved, baseline "
              "proven/achieved (deg), first round: base | new")
        for g, cs in list(groups.items()) + [("all", cases)]:
            print(f"{g:<{w}}  {_extent_summary([runs['base'][0][c] for c in cs])} | "
                  f"{_extent_summary([runs['new'][0][c] for c in cs])}")
    print("\nCPU: per case the smallest of the rounds, summed (one thread); cubes from the first round.")


if __name__ == "__main__":
    main()
