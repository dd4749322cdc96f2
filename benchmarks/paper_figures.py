"""The experiments of Hartley & Kahl §7 (../shared/papers/hartley-kahl-rotation-search-essential-matrix.md),
Figures 5–11 and the Notre-Dame times, reproduced with certinit (issue 15). A benchmark, not a test.

    python benchmarks/paper_figures.py --out /tmp/paper_figs            # the default run (a few minutes, 2 cores)
    python benchmarks/paper_figures.py --out /tmp/paper_figs --quick    # tiny sizes (seconds): the smoke test

Writes ``fig05_phases.png``, ``fig06_region.png``, ``fig07_three_points.png``, ``fig08_four_points.png``,
``fig09_time_vs_n.png``, ``fig10_pose_cubes.png``, ``fig11_pose_volume.png`` and ``figures.json`` (the numbers
behind every figure) into ``--out``. docs/paper.md sets each figure beside the paper's claim.

Data, as the paper describes it:

* Figs. 5–6: synthetic perspective pair, sideways motion, n = 20 points, 60° field of view, f = 800 px, 0.5 px
  noise; the search run *to a resolution* (``resolution_rad``: cubes undecided at the final half-side are kept,
  ``gap_tol = 0``), in the paper's mode (Hartley & Kahl's bounds as published) and in certinit's default mode.
* Figs. 7–8 and ``minimal_cases``: 3, 4 and 5 noise-free correspondences of two 360° cameras, run to a
  resolution with a bounded live set (``max_alive_cubes``: depth-first, as the paper recommends). The Python API
  requires ≥ 5 rows, so 3 and 4 points are given as 5 rows with repeated rows (a repeated correspondence adds
  the same constraint again: the feasible set is unchanged). The dimension of the solution set is estimated
  from how the surviving cubes grow per halving of the cube size: a surface ×4 per phase (d ≈ 2), curves ×2
  (d ≈ 1), points ×1 (d ≈ 0): d = slope of log2(surviving cubes) over the last phases.
* Fig. 9: time against N for 360° data (0.5/800 rad noise), certify to a 1 % gap, one thread.
* Notre-Dame sizes: synthetic perspective pairs (general motion, 50° field of view, 0.5 px noise) with 29, 794
  and 6572 correspondences — the paper's Notre-Dame image pairs are not available; their times are quoted.
* Figs. 10–11: camera pose, zeroth vs first order bound, with the cameras of a real COLMAP model (``--model``,
  default the kermit project of ../shared/data/real-projects.tar.xz: 11 registered images, like the paper's 11
  Oxford-corridor cameras), N randomly chosen 2D–3D observations per camera; surviving cubes and remaining
  rotation volume per phase, averaged over the cameras. The zeroth-order search runs under a time limit; only
  phases every run completed are averaged.

Angles are radians; volumes are cubic radians of angle-axis space, ``survived · (2·half_side)³``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

import certinit  # the installed package (an ordinary or an editable install): never the source tree, which has no _core
from certinit.synthetic import make_problem

ROOT = Path(__file__).resolve().parents[1]

SHARED = ROOT.parent / "shared"
PAPER_NOTRE_DAME_S = {29: 7.0, 794: 16.0, 6572: 6 * 60 + 21.0}


def log(msg: str) -> None:
    print(f"[paper_figures {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def phases_of(cert) -> List[Dict[str, Any]]:
    """Per-depth rows: depth, half-side (rad), tested, survived, volume (rad³), seconds."""
    return [{"depth": p.depth, "half_side_rad": p.half_side_rad, "tested": p.tested, "survived": p.survived,
             "volume_rad3": p.survived * (2.0 * p.half_side_rad) ** 3, "seconds": p.seconds}
            for p in cert.stats.phases]


def rotation_log(R: np.ndarray) -> np.ndarray:
    from certinit.rotations import rotation_log as _log
    return _log(R)


def rotation_exp(w: np.ndarray) -> np.ndarray:
    from certinit.rotations import rotation_exp as _exp
    return _exp(w)


def offsets_deg(centres: np.ndarray, R_ref: np.ndarray) -> np.ndarray:
    """Angle-axis offsets log(R · R_refᵀ) of cube centres (angle-axis, rad), in degrees."""
    from scipy.spatial.transform import Rotation
    if len(centres) == 0:
        return np.zeros((0, 3))
    rel = Rotation.from_rotvec(np.asarray(centres, float)) * Rotation.from_matrix(R_ref).inv()
    return np.degrees(rel.as_rotvec()).reshape(-1, 3)


def dimension_estimate(survived: Sequence[int], last: int = 3) -> Dict[str, Any]:
    """d = least-squares slope of log2(surviving cubes) against the phase over the last ``last`` phases
    (a halving multiplies the count of cubes covering a d-dimensional set by 2^d)."""
    s = [int(v) for v in survived]
    growth = [s[i + 1] / s[i] if s[i] > 0 else float("nan") for i in range(len(s) - 1)]
    k = min(last, len(s))
    ys = np.log2(np.maximum(np.array(s[-k:], float), 1.0))
    xs = np.arange(k, dtype=float)
    slope = float(np.polyfit(xs, ys, 1)[0]) if k >= 2 else float("nan")
    return {"dimension": max(0.0, slope), "slope_log2": slope, "growth_per_phase": growth, "fit_phases": k}


# ----------------------------------------------------------------------------------------------
# Figs. 5–6
# ----------------------------------------------------------------------------------------------
def run_fig05_06(quick: bool) -> Dict[str, Any]:
    """Sideways, n = 20, 60° FOV: phases to a resolution (paper and default modes), the paper-mode region."""
    res = 6e-3 if quick else 6.13e-4  # the paper's final half-side; the engine's halvings of π/4 end at 7.67e-4
    p = make_problem("sideways", 20, seed=0, fov_deg=60.0, noise_px=0.5)
    out: Dict[str, Any] = {"problem": {"kind": "sideways", "n": 20, "fov_deg": 60, "noise_px": 0.5, "seed": 0},
                           "resolution_rad": res}
    for mode in ("paper", "default"):
        t0 = time.perf_counter()
        c = certinit.certify_relative_pose(p.rays1, p.rays2, gap_tol=0.0, gap_abs=1e-15, resolution_rad=res,
                                           region_factor=0, time_limit_s=120, threads=1, mode=mode,
                                           max_alive_cubes=2_000_000)
        ph = phases_of(c)
        off = offsets_deg(c.survivor_centres, p.R)
        entry = {"status": c.status.name, "seconds": time.perf_counter() - t0, "upper_bound_rad": c.upper_bound_rad,
                 "phases": ph, "final_half_side_rad": ph[-1]["half_side_rad"], "final_cubes": ph[-1]["survived"],
                 "final_volume_rad3": ph[-1]["volume_rad3"],
                 "rotation_known_within_rad": ph[-1]["volume_rad3"] ** (1 / 3) if ph[-1]["volume_rad3"] > 0 else 0.0,
                 "survivor_offsets_deg": off.tolist()}
        if len(off) >= 3:
            sv = np.linalg.svd(off - off.mean(axis=0), compute_uv=False) / math.sqrt(len(off))
            half = float(ph[-1]["half_side_rad"])
            entry["region_principal_std_deg"] = sv.tolist()
            entry["region_extent_deg"] = (np.ptp(off @ np.linalg.svd(off - off.mean(axis=0))[2].T, axis=0)
                                          + 2 * math.degrees(half)).tolist()
            entry["flatness_min_over_max"] = float(sv[-1] / sv[0]) if sv[0] > 0 else float("nan")
        out[mode] = entry
        log(f"fig05/06 {mode}: {c.status.name}, {len(off)} cubes at {ph[-1]['half_side_rad']:.2e}, "
            f"{entry['seconds']:.2f} s")
    return out


def plot_fig05(d: Dict[str, Any], path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    for mode, sty in (("paper", "o-"), ("default", "s--")):
        ph = d[mode]["phases"]
        x = [r["depth"] for r in ph]
        a.plot(x, [math.log10(max(r["survived"], 1e-1)) for r in ph], sty, label=f"{mode} mode")
        b.plot(x, [math.log10(r["volume_rad3"]) if r["volume_rad3"] > 0 else float("nan") for r in ph], sty,
               label=f"{mode} mode")
    a.set_xlabel("subdivision phase")
    a.set_ylabel("log10 remaining cubes")
    b.set_xlabel("subdivision phase")
    b.set_ylabel("log10 remaining volume (rad³)")
    for ax in (a, b):
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.suptitle(f"Fig. 5: sideways, n = 20, 60° FOV, to half-side {d['paper']['final_half_side_rad']:.2e} rad")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _scatter3d_two_views(off: np.ndarray, title: str, path: str, half_deg: float) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig = plt.figure(figsize=(11, 5))
    for k, (elev, azim) in enumerate(((20, -60), (70, 30))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        if len(off):
            ax.scatter(off[:, 0], off[:, 1], off[:, 2], s=3, c=off[:, 2], cmap="viridis", depthshade=False)
        ax.view_init(elev=elev, azim=azim)
        ax.set_xlabel("ωx (deg)")
        ax.set_ylabel("ωy (deg)")
        ax.set_zlabel("ωz (deg)")
        ax.set_title(f"view {k + 1} (elev {elev}°, azim {azim}°)")
    fig.suptitle(title + f" — {len(off)} cubes of half-side {half_deg:.3f}°")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_fig06(d: Dict[str, Any], path: str) -> None:
    e = d["paper"]
    _scatter3d_two_views(np.array(e["survivor_offsets_deg"]).reshape(-1, 3),
                         "Fig. 6: remaining rotation region, sideways n = 20 (paper mode), offsets from the truth",
                         path, math.degrees(e["final_half_side_rad"]))


# ----------------------------------------------------------------------------------------------
# Figs. 7–8: minimal cases
# ----------------------------------------------------------------------------------------------
def run_minimal(quick: bool) -> Dict[str, Any]:
    """3, 4, 5 noise-free 360° correspondences to a resolution: solution sets and their dimension."""
    out: Dict[str, Any] = {}
    res = {3: 2.5e-2 if quick else 7e-4, 4: 1.2e-2 if quick else 1.8e-4, 5: 1.2e-2 if quick else 7e-4}
    for n in (3, 4, 5):
        p = make_problem("360", n, seed=1, noise_rad=0.0)
        idx = np.arange(5) % n  # ≥ 5 rows for the API: repeated rows add no new constraint
        t0 = time.perf_counter()
        c = certinit.certify_relative_pose(p.rays1[idx], p.rays2[idx], gap_tol=0.0, gap_abs=1e-15,
                                           resolution_rad=res[n], region_factor=0, time_limit_s=300, threads=1,
                                           max_alive_cubes=20_000)
        ph = phases_of(c)
        est = dimension_estimate([r["survived"] for r in ph], last=3)
        off = offsets_deg(c.survivor_centres, p.R)
        # the true rotation is in the solution set: is it in a kept cube?
        w_true = rotation_log(p.R)
        inside = bool(np.any(np.all(np.abs(c.survivor_centres - w_true) <= c.survivor_half_sides[:, None] + 1e-12,
                                    axis=1))) if len(off) else False
        expected = {3: 2, 4: 1, 5: 0}[n]
        out[str(n)] = {"points": n, "rows_given": 5, "expected_dimension": expected, **est,
                       "status": c.status.name, "upper_bound_rad": c.upper_bound_rad,
                       "resolution_rad": res[n], "final_half_side_rad": ph[-1]["half_side_rad"],
                       "final_cubes": int(len(off)), "phases": ph, "seconds": time.perf_counter() - t0,
                       "true_rotation_in_a_kept_cube": inside, "max_alive_cubes": 20_000,
                       # at most 20000 kept cube centres in the JSON (a random subset; final_cubes counts all)
                       "survivor_offsets_deg": off.tolist() if len(off) <= 20_000 else
                       off[np.random.default_rng(0).choice(len(off), 20_000, replace=False)].tolist()}
        log(f"minimal {n}: d ≈ {est['dimension']:.2f} (growth {['%.2f' % g for g in est['growth_per_phase'][-3:]]}),"
            f" {len(off)} cubes, {out[str(n)]['seconds']:.1f} s")
    return out


def plot_minimal(d: Dict[str, Any], n: int, path: str) -> None:
    e = d[str(n)]
    kind = {3: "a surface", 4: "curves"}[n]
    _scatter3d_two_views(np.array(e["survivor_offsets_deg"]).reshape(-1, 3),
                         f"Fig. {n + 4}: rotations solving {n} correspondences ({kind}; estimated d = "
                         f"{e['dimension']:.2f})", path, math.degrees(e["final_half_side_rad"]))


# ----------------------------------------------------------------------------------------------
# Fig. 9 and the Notre-Dame sizes
# ----------------------------------------------------------------------------------------------
def _timed_certify(p, **kw) -> Dict[str, Any]:
    t0 = time.perf_counter()
    c = certinit.certify_relative_pose(p.rays1, p.rays2, threads=1, **kw)
    return {"seconds": time.perf_counter() - t0, "status": c.status.name, "cubes": c.stats.cubes_tested,
            "upper_bound_rad": c.upper_bound_rad, "lower_bound_rad": c.lower_bound_rad}


def run_fig09(quick: bool) -> Dict[str, Any]:
    ns = [10, 50, 200] if quick else [10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000, 20000]
    seeds = [0] if quick else [0, 1, 2]
    # warm-up (imports, the RANSAC start's first call) outside the timings
    w = make_problem("360", 10, seed=99, noise_rad=0.5 / 800)
    certinit.certify_relative_pose(w.rays1, w.rays2, region_factor=0, threads=1)
    rows = []
    for n in ns:
        runs = [_timed_certify(make_problem("360", n, seed=s, noise_rad=0.5 / 800), gap_tol=0.01, region_factor=0,
                               time_limit_s=60) for s in seeds]
        rows.append({"N": n, "seconds_median": float(np.median([r["seconds"] for r in runs])),
                     "cubes_median": float(np.median([r["cubes"] for r in runs])), "runs": runs})
        log(f"fig09 N = {n}: {rows[-1]['seconds_median']:.3f} s")
    return {"data": "360° pairs (spherical_pair), 0.5/800 rad noise, 30° rotation, seeds " + str(seeds),
            "settings": {"gap_tol": 0.01, "region_factor": 0, "threads": 1, "mode": "default"},
            "N": [r["N"] for r in rows], "seconds": [r["seconds_median"] for r in rows], "rows": rows}


def plot_fig09(d: Dict[str, Any], path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.loglog(d["N"], d["seconds"], "o-", label="certinit (default mode, 1 thread)")
    ax.axhline(10, color="r", ls=":", label="paper: < 10 s even for large N")
    ax.set_xlabel("N (correspondences)")
    ax.set_ylabel("seconds (median of seeds)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Fig. 9: time against N, 360° data")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_notre_dame(quick: bool) -> Dict[str, Any]:
    ns = [29] if quick else [29, 794, 6572]
    seeds = [0] if quick else [0, 1, 2]
    rows = []
    for n in ns:
        row: Dict[str, Any] = {"correspondences": n, "paper_seconds": PAPER_NOTRE_DAME_S[n]}
        for label, kw in (("default", dict(gap_tol=0.01, region_factor=0)),
                          ("paper_mode", dict(gap_tol=0.01, region_factor=0, mode="paper")),
                          ("certify_defaults", dict(gap_tol=0.01, gap_abs=1e-6, region_factor=1.5,
                                                    max_error_rad=math.atan2(4.0, 800.0)))):
            # the paper's bounds on 6572 points take minutes: one seed keeps the default run within ~10 min
            use = seeds[:1] if label == "paper_mode" and n > 1000 else seeds
            runs = [_timed_certify(make_problem("general", n, seed=s, fov_deg=50.0, noise_px=0.5),
                                   time_limit_s=1.0 if quick else 120, **kw) for s in use]
            row[label] = {"seconds_median": float(np.median([r["seconds"] for r in runs])),
                          "seconds_max": float(max(r["seconds"] for r in runs)),
                          "statuses": [r["status"] for r in runs], "runs": runs}
        rows.append(row)
        log(f"notre-dame size {n}: default {row['default']['seconds_median']:.2f} s, paper mode "
            f"{row['paper_mode']['seconds_median']:.2f} s (paper {PAPER_NOTRE_DAME_S[n]:.0f} s)")
    return {"data": "synthetic perspective pairs, general motion, 50° FOV, f = 800 px, 0.5 px noise, seeds "
                    + str(seeds) + " (the Notre-Dame pairs themselves are not available)",
            "settings": {"gap_tol": 0.01, "threads": 1,
                         "certify_defaults": "region_factor 1.5, tau = 4 px, gap_abs 1e-6 (certinit certify)"},
            "rows": rows}


# ----------------------------------------------------------------------------------------------
# Figs. 10–11: camera pose, zeroth vs first order
# ----------------------------------------------------------------------------------------------
def default_model() -> str:
    for cand in ("/tmp/real/kermit/sparse/0",):
        if os.path.isdir(cand):
            return cand
    import atexit
    import shutil
    work = tempfile.mkdtemp(prefix="paper_figures_")
    atexit.register(shutil.rmtree, work, True)  # the unpacked projects go when the script ends
    subprocess.run(["tar", "xJf", str(SHARED / "data" / "real-projects.tar.xz"), "-C", work], check=True)
    return os.path.join(work, "kermit", "sparse", "0")


def run_fig10_11(model: str, quick: bool) -> Dict[str, Any]:
    import pycolmap
    from certinit.audit import image_observations

    rec = pycolmap.Reconstruction(model)
    ids = sorted(rec.reg_image_ids())
    if quick:
        ids = ids[:1]
    ns = [10] if quick else [10, 50]
    zeroth_limit = 0.5 if quick else 10.0
    out: Dict[str, Any] = {"model": model, "cameras": len(ids), "N": ns, "zeroth_time_limit_s": zeroth_limit,
                           "first_time_limit_s": 60.0, "per_N": {}}
    for n in ns:
        per_bound: Dict[str, List[Dict[str, Any]]] = {"zeroth": [], "first": []}
        for iid in ids:
            img = rec.images[iid]
            X, rays, _ = image_observations(rec, iid, np.zeros((0, 2)), rec.cameras[img.camera_id])
            if len(X) < n:
                continue
            sel = np.random.default_rng(iid).choice(len(X), size=n, replace=False)
            for bound in ("first", "zeroth"):
                t0 = time.perf_counter()
                c = certinit.certify_camera_pose(X[sel], rays[sel], bound=bound, gap_tol=0.01, threads=1,
                                                 time_limit_s=zeroth_limit if bound == "zeroth" else 60.0)
                ph = phases_of(c)
                complete = ph if c.status.is_final else ph[:-1]  # the phase in progress at a limit is partial
                per_bound[bound].append({"image_id": iid, "status": c.status.name, "cubes": c.stats.cubes_tested,
                                         "seconds": time.perf_counter() - t0, "phases": complete,
                                         "upper_bound_rad": c.upper_bound_rad, "lower_bound_rad": c.lower_bound_rad})
        entry: Dict[str, Any] = {}
        for bound, runs in per_bound.items():
            depth = max((len(r["phases"]) for r in runs), default=0)
            mean_s, mean_v, counted = [], [], []
            for k in range(depth):
                # a run that finished before phase k contributes 0 cubes there; one stopped by its limit earlier
                # than k does not contribute (its phase k is unknown)
                vals = [r["phases"][k] if k < len(r["phases"]) else None for r in runs
                        if k < len(r["phases"]) or r["status"] == "OPTIMAL"]
                if not vals:
                    break
                mean_s.append(float(np.mean([v["survived"] if v else 0 for v in vals])))
                mean_v.append(float(np.mean([v["volume_rad3"] if v else 0.0 for v in vals])))
                counted.append(len(vals))
            entry[bound] = {"mean_survived": mean_s, "mean_volume_rad3": mean_v, "runs_counted": counted,
                            "statuses": [r["status"] for r in runs],
                            "mean_seconds": float(np.mean([r["seconds"] for r in runs])) if runs else float("nan"),
                            "mean_cubes_tested": float(np.mean([r["cubes"] for r in runs])) if runs else float("nan"),
                            "runs": runs}
        z, f = entry["zeroth"]["mean_survived"], entry["first"]["mean_survived"]
        zv, fv = entry["zeroth"]["mean_volume_rad3"], entry["first"]["mean_volume_rad3"]
        nz = len(per_bound["zeroth"])
        # ratios only where every camera's zeroth-order run completed the phase (a mean over the few runs that
        # got further would be biased towards the easy cameras), from phase 2 on (phases 0-1 are the same grid)
        full = [k for k in range(min(len(z), len(f))) if k >= 2 and f[k] > 0
                and entry["zeroth"]["runs_counted"][k] == nz]
        ratios = [z[k] / f[k] for k in full]
        vratios = [zv[k] / fv[k] for k in full]
        entry["ratio_phases"] = full
        entry["survived_ratio_per_phase"] = ratios
        entry["zeroth_over_first_cubes"] = float(np.median(ratios)) if ratios else float("nan")
        entry["zeroth_over_first_volume"] = float(np.median(vratios)) if vratios else float("nan")
        entry["zeroth_over_first_tested_lower_bound"] = (entry["zeroth"]["mean_cubes_tested"]
                                                         / entry["first"]["mean_cubes_tested"])
        out["per_N"][str(n)] = entry
        log(f"fig10/11 N = {n}: zeroth/first surviving cubes {entry['zeroth_over_first_cubes']:.1f}, "
            f"first {entry['first']['mean_seconds']:.2f} s, zeroth {entry['zeroth']['statuses']}")
    first_n = str(ns[0])
    out["zeroth_over_first_cubes"] = out["per_N"][first_n]["zeroth_over_first_cubes"]
    out["zeroth_over_first_cubes_by_N"] = {k: v["zeroth_over_first_cubes"] for k, v in out["per_N"].items()}
    out["zeroth_over_first_volume_by_N"] = {k: v["zeroth_over_first_volume"] for k, v in out["per_N"].items()}
    return out


def plot_fig10_11(d: Dict[str, Any], path10: str, path11: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    for key, path, ylabel, num in (("mean_survived", path10, "log10 remaining cubes (mean over cameras)", 10),
                                   ("mean_volume_rad3", path11, "log10 remaining volume, rad³ (mean)", 11)):
        fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
        for ax, bound in zip(axes, ("zeroth", "first")):
            for i, n in enumerate(d["N"]):
                e = d["per_N"][str(n)][bound]
                ys = [math.log10(y) if y > 0 else float("nan") for y in e[key]]
                total = max(e["runs_counted"]) if e["runs_counted"] else 0
                nfull = sum(1 for c in e["runs_counted"] if c == total)
                ax.plot(range(nfull), ys[:nfull], "o-", color=f"C{i}", label=f"N = {n}")
                if nfull < len(ys):  # phases only some cameras' runs completed before the time limit
                    ax.plot(range(nfull - 1, len(ys)), ys[nfull - 1:], "o:", color=f"C{i}", alpha=0.5,
                            label=f"N = {n}, fewer cameras")
            ax.set_title(f"{bound} order bound")
            ax.set_xlabel("subdivision phase")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8)
        axes[0].set_ylabel(ylabel)
        project = os.path.basename(os.path.dirname(os.path.dirname(d["model"])))
        fig.suptitle(f"Fig. {num}: camera pose, {d['cameras']} cameras of {project}"
                     f" (zeroth stopped at {d['zeroth_time_limit_s']:g} s)")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)


# ----------------------------------------------------------------------------------------------
def _strip(o: Any) -> Any:
    """JSON-safe (NaN → None)."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _strip(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_strip(v) for v in o]
    if isinstance(o, (np.floating,)):
        return _strip(float(o))
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return o


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--quick", action="store_true", help="tiny sizes (a smoke run of seconds)")
    ap.add_argument("--model", default=None, help="COLMAP model for Figs. 10-11 (default: kermit's sparse/0)")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    model = args.model or default_model()
    fig56 = run_fig05_06(args.quick)
    minimal = run_minimal(args.quick)
    fig09 = run_fig09(args.quick)
    notre = run_notre_dame(args.quick)
    fig1011 = run_fig10_11(model, args.quick)
    out = {
        "command": "python benchmarks/paper_figures.py" + (" --quick" if args.quick else "") + f" --out {args.out}",
        "quick": args.quick, "certinit_version": certinit.__version__, "machine": platform.machine(),
        "cpus": os.cpu_count(), "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "fig05": {k: v for k, v in fig56.items()},
        "minimal_cases": minimal,
        "fig09": fig09,
        "notre_dame": notre,
        "fig10": fig1011,
    }
    # Fig. 6 reads the same run as Fig. 5; Fig. 11 the same as Fig. 10
    out["fig06"] = {"see": "fig05.paper.survivor_offsets_deg",
                    "flatness_min_over_max": fig56["paper"].get("flatness_min_over_max"),
                    "region_extent_deg": fig56["paper"].get("region_extent_deg"),
                    "region_principal_std_deg": fig56["paper"].get("region_principal_std_deg")}
    out["fig11"] = {"see": "fig10.per_N.*.*.mean_volume_rad3",
                    "zeroth_over_first_volume_by_N": fig1011["zeroth_over_first_volume_by_N"]}
    plot_fig05(fig56, os.path.join(args.out, "fig05_phases.png"))
    plot_fig06(fig56, os.path.join(args.out, "fig06_region.png"))
    plot_minimal(minimal, 3, os.path.join(args.out, "fig07_three_points.png"))
    plot_minimal(minimal, 4, os.path.join(args.out, "fig08_four_points.png"))
    plot_fig09(fig09, os.path.join(args.out, "fig09_time_vs_n.png"))
    plot_fig10_11(fig1011, os.path.join(args.out, "fig10_pose_cubes.png"),
                  os.path.join(args.out, "fig11_pose_volume.png"))
    out["total_seconds"] = time.perf_counter() - t0
    with open(os.path.join(args.out, "figures.json"), "w", encoding="utf-8") as fh:
        json.dump(_strip(out), fh, indent=1)
        fh.write("\n")
    log(f"done in {out['total_seconds']:.1f} s: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
