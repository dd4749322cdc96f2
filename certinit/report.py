"""Summaries of the ``certinit_certificates`` table (behind ``certinit report``)."""

from __future__ import annotations

import csv
import json
import math
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from .database_writer import ALL_STATUSES, CERT_COLUMN_NAMES, read_certificates

PERCENTILES = (0, 50, 90, 99, 100)


def _dist(values: Sequence[Optional[float]]) -> Optional[Dict[str, float]]:
    """Percentiles, mean and count of the finite values (None and NaN are left out); None when there are none."""
    v = np.array([x for x in values if x is not None and math.isfinite(x)], float)
    if v.size == 0:
        return None
    out = {f"p{p}": float(np.percentile(v, p)) for p in PERCENTILES}
    out["mean"] = float(v.mean())
    out["count"] = int(v.size)
    return out


def summarize(rows: List[Dict[str, Any]], *, worst: int = 10) -> Dict[str, Any]:
    """Counts by status, distributions of bounds (rad and px), the worst pairs."""
    by_status = {s: 0 for s in ALL_STATUSES}
    for r in rows:
        by_status[r["status"]] = by_status.get(r["status"], 0) + 1
    eng = [r for r in rows if r.get("upper_bound_rad") is not None]
    rel_gap = [(r["gap_rad"] / r["upper_bound_rad"]) if r["upper_bound_rad"] else 0.0 for r in eng]
    dist = {
        "upper_bound_rad": _dist([r["upper_bound_rad"] for r in eng]),
        "lower_bound_rad": _dist([r["lower_bound_rad"] for r in eng]),
        "gap_rad": _dist([r["gap_rad"] for r in eng]),
        "relative_gap": _dist(rel_gap),
        "upper_bound_px": _dist([r["upper_bound_px"] for r in eng]),
        "gap_px": _dist([r["gap_px"] for r in eng]),
        "seconds": _dist([r["seconds"] for r in rows if r.get("seconds") is not None]),
        "num_used": _dist([r["num_used"] for r in rows if r.get("num_used") is not None]),
        # The region's extents of OPTIMAL pairs (an AMBIGUOUS pair stops at its witness, with wide extents).
        "rotation_extent_deg": _dist([r.get("rotation_extent_deg") for r in eng if r["status"] == "OPTIMAL"]),
        "translation_extent_deg": _dist([r.get("translation_extent_deg") for r in eng if r["status"] == "OPTIMAL"]),
    }
    keys = ("pair_id", "image_name1", "image_name2", "status", "upper_bound_px", "lower_bound_px", "gap_px",
            "upper_bound_rad", "lower_bound_rad", "rotation_extent_deg", "translation_extent_deg",
            "geometry_written", "written_pose", "geometry_certified", "num_used", "num_dropped", "seconds", "reason")
    worst_ub = sorted(eng, key=lambda r: -r["upper_bound_px"])[:worst]
    not_ok = [r for r in rows if r["status"] != "OPTIMAL"]
    # The worst pairs of each status, by what makes a pair of that status bad. AMBIGUOUS: the witness that fits
    # best against the returned pose (witness cost / UB, smallest first; the CLI stops at the first witness, so
    # the extents are mostly 180° and say nothing). INCONSISTENT: the best pose found farthest above τ (the lower
    # bound of an INCONSISTENT pair is τ itself).
    def witness_ratio(r: Dict[str, Any]) -> float:
        w, ub = r.get("witness_cost_rad"), r.get("upper_bound_rad")
        return w / ub if w is not None and ub and math.isfinite(w) else math.inf

    badness = {
        "OPTIMAL": lambda r: -max(r.get("rotation_extent_deg") or 0.0, (r.get("translation_extent_deg") or 0.0) / 5),
        "AMBIGUOUS": witness_ratio,
        "INCONSISTENT": lambda r: -(r.get("upper_bound_px") or 0.0),
    }
    worst_by_status: Dict[str, List[Dict[str, Any]]] = {}
    for st in sorted({r["status"] for r in rows}):
        members = [r for r in rows if r["status"] == st]
        key = badness.get(st, lambda r: -(r.get("upper_bound_px") or 0.0))
        worst_by_status[st] = [{k: r.get(k) for k in keys} for r in sorted(members, key=key)[:max(worst, 0)]]
    return {
        "pairs": len(rows),
        "by_status": by_status,
        "geometries_written": sum(1 for r in rows if r.get("geometry_written")),
        "correspondences_used": int(sum(r.get("num_used") or 0 for r in rows)),
        "correspondences_dropped": int(sum(r.get("num_dropped") or 0 for r in rows)),
        "distributions": dist,
        "worst_upper_bound": [{k: r.get(k) for k in keys} for r in worst_ub],
        "not_optimal": [{k: r.get(k) for k in keys} for r in not_ok[:max(worst, 0)]],
        "worst_by_status": worst_by_status,
        "not_written": sum(1 for r in rows if not r.get("geometry_written")),
        "written_pose": written_pose_summary(rows),
        "certinit_versions": sorted({str(r.get("certinit_version")) for r in rows}),
        "settings": sorted({r.get("settings") for r in rows}),
    }


def written_pose_summary(rows: List[Dict[str, Any]]) -> Dict[str, Any]:
    """What the rows of the pairs that passed the write policy hold now (docs/database.md, "The written pose"):
    counts by ``written_pose``, the pairs kept as COLMAP stored them although not certified, and the written
    poses' exact L∞ errors against the L∞ optimum's (px)."""
    passed = [r for r in rows if r.get("written_pose") is not None]
    counts = {k: sum(1 for r in passed if r.get("written_pose") == k)
              for k in ("refined", "colmap", "linf", "colmap_outside_region")}
    kept_uncertified = [r for r in passed if r.get("written_pose") == "colmap_outside_region"]

    def px(r: Dict[str, Any], col: str) -> Optional[float]:
        v, f = r.get(col), r.get("focal_px")
        return None if v is None or f is None else math.tan(v) * f

    return {
        "counts": counts,
        "written_max_error_px": _dist([px(r, "written_max_error_rad") for r in passed if r.get("geometry_certified")]),
        "upper_bound_px": _dist([r.get("upper_bound_px") for r in passed if r.get("geometry_certified")]),
        "kept_not_certified": [{k: r.get(k) for k in ("image_name1", "image_name2", "reason")}
                               for r in kept_uncertified],
    }


def load_summary(database: str, *, worst: int = 10) -> Dict[str, Any]:
    return summarize(read_certificates(database), worst=worst)


def format_text(s: Dict[str, Any]) -> str:
    lines = [f"{s['pairs']} certificate(s); {s['geometries_written']} geometries written; "
             f"{s['correspondences_used']} correspondences used, {s['correspondences_dropped']} dropped"]
    lines.append("by status: " + ", ".join(f"{k} {v}" for k, v in s["by_status"].items() if v or k == "OPTIMAL"))
    d = s["distributions"]
    hdr = "                 " + " ".join(f"{k:>11}" for k in ("min", "median", "p90", "p99", "max"))
    lines.append(hdr)
    for name, label, scale, fmt in (("upper_bound_px", "upper bound [px]", 1, "{:11.4f}"),
                                    ("gap_px", "gap [px]", 1, "{:11.2e}"),
                                    ("upper_bound_rad", "upper bnd [mrad]", 1e3, "{:11.4f}"),
                                    ("relative_gap", "relative gap", 1, "{:11.2e}"),
                                    ("seconds", "seconds", 1, "{:11.3f}")):
        v = d.get(name)
        if v:
            lines.append(f"{label:<17}" + " ".join(fmt.format(v[f'p{p}'] * scale) for p in PERCENTILES))
    for name, label in (("rotation_extent_deg", "OPTIMAL: rotation extent [deg]"),
                        ("translation_extent_deg", "OPTIMAL: baseline extent [deg]")):
        v = d.get(name)
        if v:
            lines.append(f"{label:<31}" + " ".join(f"{v[f'p{p}']:6.2f}" for p in PERCENTILES))
    for st, members in s.get("worst_by_status", {}).items():
        if st == "OPTIMAL" or not members:
            continue
        lines.append(f"{st} ({s['by_status'].get(st, len(members))}), worst {len(members)}:")
        for r in members:
            lines.append(f"  {r['image_name1']} {r['image_name2']}: UB {_px(r['upper_bound_px'])} LB "
                         f"{_px(r['lower_bound_px'])}; {r['reason']}")
    wp = s.get("written_pose")
    if wp and sum(wp["counts"].values()):
        c = wp["counts"]
        lines.append(f"written poses: {c['refined']} refined (robust least squares inside the certified region), "
                     f"{c['colmap']} COLMAP's kept as stored (inside the region, fits as well), {c['linf']} L∞ "
                     f"optimum; {c['colmap_outside_region']} kept as stored, not certified (COLMAP's fits better but "
                     "lies outside the region)")
        e, u = wp.get("written_max_error_px"), wp.get("upper_bound_px")
        if e and u:
            lines.append(f"  L∞ error of the written poses: median {e['p50']:.2f} px (the L∞ optimum's: median "
                         f"{u['p50']:.2f} px; every written pose is within its certified level L)")
        for r in wp["kept_not_certified"][:max(len(s.get("worst_upper_bound") or []), 1)]:
            lines.append(f"  kept: {r['image_name1']} {r['image_name2']}: {r['reason']}")
    if s["worst_upper_bound"]:
        lines.append(f"worst {len(s['worst_upper_bound'])} pair(s) by upper bound:")
        for r in s["worst_upper_bound"]:
            lines.append(f"  {r['image_name1']} {r['image_name2']}: {r['status']} UB {r['upper_bound_px']:.3f} px "
                         f"LB {r['lower_bound_px']:.3f} px ({r['num_used']} corr., {r['seconds']:.2f} s)")
    return "\n".join(lines)


def _px(v: Optional[float]) -> str:
    return "?" if v is None else f"{v:.2f} px"


def write_csv(rows: List[Dict[str, Any]], fh) -> None:
    w = csv.writer(fh)
    w.writerow(CERT_COLUMN_NAMES)
    for r in rows:
        w.writerow([r.get(c) for c in CERT_COLUMN_NAMES])


def to_json(s: Dict[str, Any]) -> str:
    return json.dumps(s, indent=2, sort_keys=False)
