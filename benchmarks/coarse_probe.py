#!/usr/bin/env python
"""Which second-order term keeps coarse cubes alive: UNSOUND probes of the coupled test (not a test).

../shared/docs/coarse-bounds.md §4 step 1 (issue 32, part 2). At half-sides π/32–π/128 on narrow-field pairs neither
the zeroth-order nor the coupled test prunes. The coupled test's allowances there are all of second order: the
rotation remainder κ ≈ 1.5σ² (common to every row), the curvature λ_m|g|L_m of the cut families (check V2) and the
bilinear remainder η of each row. The probes (``_ablation`` keys, engine ``relpose/coupled/probe.rs``) shrink them
WITHOUT PROOF, to see which one binds:

* ``(a) κ·sinθ``: κ_i = κ·sin θ_i, θ_i = ∠(v'_i, c) with c the centre of the smallest cap holding the pair's
  second-image bearings (``probe_kappa_sin_theta``; the R1 candidate's scale, more generous than R1 itself, which
  must carry the common part in a larger s-box);
* ``(b) η=0``: no bilinear remainder in any row (``probe_eta_zero``; what R2 could at best remove);
* ``(c) a+b``: both;
* ``(d) no curv``: no curvature term λ_m|g|L_m in V2 (``probe_curvature_zero``; not a candidate, a control);
* ``(e) a+d``, ``(f) b+d``, ``(g) a+b+d``: with it;
* ``(h) polar``: V2's curvature bounded by polarisation as well, min(λ_m|g|L_m, ‖ℓ − σK(g × w̄)‖₁²/4)
  (``curvature_polarisation: "plain"``; SOUND), and ``(i) a+h``, ``(j) a+b+h``;
* at the engine's own coupled depths instead of up to 0.2 rad: ``(k) h, default depths``; and up to 0.06 rad
  (π/64): ``(l) to π/64`` with no probe, ``(m) h to π/64``. These three are sound.
* ``(n) scaled``: the polarisation of (βs·ℓ)(s·b)/β with the best β > 0, min over β of ‖βℓ − b‖₁²/(4β)
  (``curvature_polarisation: "scaled"``; SOUND), and at the engine's depths ``(o) n, dflt`` and up to 0.06
  ``(p) n to π/64``.
* ``(q) off, dflt``: the engine's depths with V2's curvature term λ_m|g|L_m alone (``curvature_polarisation: "off"``;
  SOUND): the engine's default before the scaled polarisation became it (``default`` below is now ``(o)``).

The searches with an unsound probe on ((a), (b), (d) and their combinations) are NOT certificates (they may prune
cubes holding a reaching rotation); only their work is compared. Variants (a)–(j) run the coupled test on every cube
the LP keeps up to half-side 0.2 rad (``coupled_max_half``; at that limit its per-depth switch never turns it off),
the baseline likewise with no probe. ``default`` (the engine's defaults, no probe) is the reference run that
selects the pairs.

Problems: the pairs of a shared project (default sacre_coeur; ≥ 15 verified inliers) that end INCONSISTENT at the
CLI's settings (τ = 4 px at the pair's focal length, region factor 1.5, stop at a witness). One engine thread, CPU
time of this process; the variants run one after the other per pair, on the same RANSAC start. Printed: per
variant the cubes, CPU and statuses with ratios to the baseline, then per depth (half-side) side by side: the cubes
tested (and baseline ÷ variant), the cubes the LP kept, those the coupled test then pruned (and their share of the
kept), the coupled tests run (the shorter system's and the whole system's both count), the share of their
correspondences that fell back to zeroth-order cuts (a corner family failed V1 or V2), and the tests whose chart
box could not be proven.

Usage:  nice -n 10 python benchmarks/coarse_probe.py [--project sacre_coeur] [--pairs ID,ID,...]
                                                    [--variants '(a),(h)'] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import tempfile
import time
from collections import defaultdict
from pathlib import Path

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
SHARED_PROJECTS = ("kermit", "bundler_et", "sacre_coeur")
COUPLED_MAX_HALF = 0.2

BASE = {"coupled_max_half": COUPLED_MAX_HALF}
VARIANTS = {
    "baseline": BASE,
    "(a) κ·sinθ": {**BASE, "probe_kappa_sin_theta": True},
    "(b) η=0": {**BASE, "probe_eta_zero": True},
    "(c) a+b": {**BASE, "probe_kappa_sin_theta": True, "probe_eta_zero": True},
    "(d) no curv": {**BASE, "probe_curvature_zero": True},
    "(e) a+d": {**BASE, "probe_kappa_sin_theta": True, "probe_curvature_zero": True},
    "(f) b+d": {**BASE, "probe_eta_zero": True, "probe_curvature_zero": True},
    "(g) a+b+d": {**BASE, "probe_kappa_sin_theta": True, "probe_eta_zero": True, "probe_curvature_zero": True},
    "(h) polar": {**BASE, "curvature_polarisation": "plain"},
    "(i) a+h": {**BASE, "probe_kappa_sin_theta": True, "curvature_polarisation": "plain"},
    "(j) a+b+h": {**BASE, "probe_kappa_sin_theta": True, "probe_eta_zero": True, "curvature_polarisation": "plain"},
    "(k) h, dflt": {"curvature_polarisation": "plain"},
    "(l) to π/64": {"coupled_max_half": 0.06},
    "(m) h to π/64": {"coupled_max_half": 0.06, "curvature_polarisation": "plain"},
    "(n) scaled": {**BASE, "curvature_polarisation": "scaled"},
    "(o) n, dflt": {"curvature_polarisation": "scaled"},
    "(p) n to π/64": {"coupled_max_half": 0.06, "curvature_polarisation": "scaled"},
    "(q) off, dflt": {"curvature_polarisation": "off"},
}


def database_path(project: str) -> str:
    """`project` as a folder with database.db, else one of the shared projects (unpacked into a temporary folder)."""
    if (Path(project) / "database.db").is_file():
        return str(Path(project) / "database.db")
    if project not in SHARED_PROJECTS:
        raise SystemExit(f"{project}: neither a folder with database.db nor one of {', '.join(SHARED_PROJECTS)}")
    work = tempfile.mkdtemp(prefix="certinit-probe-")
    subprocess.run(["tar", "xJf", str(SHARED / "data" / "real-projects.tar.xz"), "-C", work], check=True)
    return str(Path(work) / project / "database.db")


def run(pc, focal: float, init, settings, ablation: dict):
    """One certificate of the pair with the CLI's settings (as ``certify_correspondences``) and the switches."""
    from certinit.relative_pose import certify_relative_pose

    tau = math.atan2(settings.max_error_px, focal)
    t0 = time.process_time()
    cert = certify_relative_pose(
        pc.rays1, pc.rays2, gap_tol=settings.gap_tol, gap_abs=settings.gap_abs, time_limit_s=settings.time_limit_s,
        threads=1, initial_pose=init, mode=settings.mode, max_cubes=settings.max_cubes, max_error_rad=tau,
        region_factor=settings.region_factor, max_rotation_extent_deg=settings.max_rotation_extent_deg,
        max_translation_extent_deg=settings.max_translation_extent_deg, stop_if_ambiguous=settings.stop_if_ambiguous,
        _ablation=ablation or None)
    return cert, time.process_time() - t0


def ratio(x: float, base: float) -> str:
    return f"{x / base:.2f}" if base else "–"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--project", default="sacre_coeur", help="a shared project's name or a folder with database.db")
    ap.add_argument("--pairs", default="", help="comma-separated pair ids to run (skips the selecting default run)")
    ap.add_argument("--variants", default="", help="comma-separated variant labels' leading tags, e.g. '(a),(h)' "
                    "(the baseline always runs)")
    ap.add_argument("--json", help="write the totals and per-depth sums as JSON")
    args = ap.parse_args()

    import certinit
    from certinit.colmap.reader import BearingCache, pair_correspondences, read_project
    from certinit.runner.pair import CertifySettings, pair_focal_px
    from certinit.relative_pose import ransac_relative_pose

    print(f"certinit from {Path(certinit.__file__).parent}")
    project = read_project(database_path(args.project))
    cache = BearingCache(project)
    settings = CertifySettings(time_limit_s=60.0)
    only = {int(p) for p in args.pairs.split(",") if p}
    tags = [t for t in args.variants.split(",") if t]
    variants = {k: v for k, v in VARIANTS.items() if k == "baseline" or not tags or k.split()[0] in tags}
    # variant → [pairs, cubes, CPU s, statuses]; (variant, half-side) → per-depth sums
    totals: dict = {v: [0, 0, 0.0, defaultdict(int)] for v in ("default", *variants)}
    per_depth: dict = defaultdict(lambda: defaultdict(int))
    chosen = []
    for pid in sorted(project.geometries):
        if only and pid not in only:
            continue
        pc = pair_correspondences(project, pid, cache)
        if pc.error is not None or pc.num_used < 15:
            continue
        focal = pair_focal_px(project, pc.image_id1, pc.image_id2)
        init = ransac_relative_pose(pc.rays1, pc.rays2, math.atan2(settings.ransac_max_error_px, focal))
        names = ("default", *variants) if not only else tuple(variants)
        line = []
        for vname in names:
            cert, cpu = run(pc, focal, init, settings, {} if vname == "default" else variants[vname])
            if vname == "default" and cert.status.name != "INCONSISTENT":
                break
            tot = totals[vname]
            tot[0] += 1
            tot[1] += cert.stats.cubes_tested
            tot[2] += cpu
            tot[3][cert.status.name] += 1
            line.append(f"{vname} {cert.stats.cubes_tested} {cpu:.2f}s {cert.status.name[:3]}")
            cbd = cert.stats.coupled_by_depth
            for ph in cert.stats.phases:
                d = per_depth[(vname, round(ph.half_side_rad, 9))]
                d["tested"] += ph.tested
                d["lp_kept"] += ph.tested - ph.pruned_strip - ph.pruned_lp
                d["pruned_coupled"] += ph.pruned_coupled
                d["survived"] += ph.survived
                if ph.depth < len(cbd):
                    c = cbd[ph.depth]
                    d["coupled_tests"] += c.tests
                    d["coupled_pruned"] += c.pruned
                    d["fallbacks"] += c.zeroth_order_fallbacks
                    d["correspondences"] += c.correspondences
                    d["box_unproven"] += c.box_unproven
        if not line:
            continue
        chosen.append(pid)
        print(f"{pid} N={pc.num_used}: " + " | ".join(line), flush=True)

    base = totals["baseline"]
    print(f"\n{len(chosen)} pairs ({args.project}, INCONSISTENT at the default): {','.join(map(str, chosen))}")
    print(f"{'variant':<13}{'pairs':>6}{'cubes':>11}{'÷ base':>8}{'CPU s':>9}{'× base':>8}  statuses")
    for vname, (n, cubes, cpu, st) in totals.items():
        if n:
            print(f"{vname:<13}{n:>6}{cubes:>11}{ratio(base[1], cubes):>8}{cpu:>9.2f}{ratio(cpu, base[2]):>8}  "
                  + ", ".join(f"{k} {v}" for k, v in sorted(st.items())))
    halves = sorted({h for (_, h) in per_depth}, reverse=True)
    print(f"\nper depth{'':<6}{'tested':>10}{'÷ base':>7}{'LP kept':>9}{'coupled':>9}{'share':>7}"
          f"{'tests':>9}{'fallback':>9}{'box unpr.':>10}")
    for half in halves:
        b = per_depth.get(("baseline", half), {})
        print(f"half-side {half:.6f} (π/{math.pi / half:.0f})")
        for vname in totals:
            d = per_depth.get((vname, half))
            if d is None:
                continue
            fb = d["fallbacks"] / d["correspondences"] if d["correspondences"] else 0.0
            share = d["pruned_coupled"] / d["lp_kept"] if d["lp_kept"] else 0.0
            print(f"  {vname:<13}{d['tested']:>10}{ratio(b.get('tested', 0), d['tested']):>7}{d['lp_kept']:>9}"
                  f"{d['pruned_coupled']:>9}{share:>7.3f}{d['coupled_tests']:>9}{fb:>9.3f}{d['box_unproven']:>10}")
    if args.json:
        out = {"pairs": chosen,
               "totals": {v: {"pairs": n, "cubes": c, "cpu_s": s, "statuses": dict(st)}
                          for v, (n, c, s, st) in totals.items()},
               "per_depth": [{"variant": v, "half_side": h, **dict(d)} for (v, h), d in per_depth.items()]}
        Path(args.json).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
