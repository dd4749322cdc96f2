"""Summaries of the ``certinit_certificates`` table (behind ``certinit report``)."""

from __future__ import annotations

import csv
import json
import math
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from ..bounds_view import NOT_BOUNDED, extent_bounded, fmt_extent
from ..certificate import ALL_STATUS_NAMES, FAILED_STATUS, SKIPPED_STATUS, CertificateStatus
from ..colmap.writer import CERT_COLUMN_NAMES, read_certificates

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


#: statuses whose lower bound is not a convergence bound: the lower bound of an INCONSISTENT pair is τ itself; its
#: gap is left out of the distributions. An AMBIGUOUS pair's is one where its row says ``gap_reached`` (the default;
#: not where ``certify --decide-only`` stopped it at its witness): :func:`has_gap`.
NO_GAP_STATUSES = (CertificateStatus.INCONSISTENT.name,)


def has_gap(r: Dict[str, Any]) -> bool:
    """The row's lower bound is a convergence bound, its gap one to report: every status but INCONSISTENT, and an
    AMBIGUOUS row only where the search closed its gap (``gap_reached``; rows from before that column: no)."""
    if r.get("status") in NO_GAP_STATUSES:
        return False
    return CertificateStatus.of(r.get("status")) is not CertificateStatus.AMBIGUOUS or bool(r.get("gap_reached"))

#: what a status means for the pair's row, in one phrase (the text report's section headers)
STATUS_WORDS = {s.name: words for s, words in (
    (CertificateStatus.OPTIMAL, "the certified L∞ optimum"),
    (CertificateStatus.AMBIGUOUS, "the certified optimum, but poses beyond a region threshold fit as well: the "
                                  "inliers do not pin the pose down (not written with the default --write pinned)"),
    (CertificateStatus.INCONSISTENT, "proven: no pose fits every inlier within τ (their lower bound is τ; not written "
                                     "with the default --write pinned)"),
    (CertificateStatus.TIME_LIMIT, "a limit ended the search before a decision; the bounds are valid (not written with "
                                   "the default --write pinned)"),
    (CertificateStatus.CUBE_LIMIT, "a limit ended the search before a decision; the bounds are valid (not written with "
                                   "the default --write pinned)"),
    (CertificateStatus.RESOLUTION_LIMIT, "a limit ended the search before a decision; the bounds are valid (not "
                                         "written with the default --write pinned)"),
    (CertificateStatus.NUMERICAL_ERROR, "the pose's exact error is not a number: nothing certified, never written"),
)}
STATUS_WORDS[SKIPPED_STATUS] = "not certified (too few valid correspondences, or the input)"
STATUS_WORDS[FAILED_STATUS] = "not certified: an error (run certify again: a failed pair is always retried)"

#: the ``row`` of a per-pair record: what the pair's two_view_geometries row holds (or would hold, dry run)
ROW_WORDS = {
    "refined": "written by certinit: the refined pose",
    "linf": "written by certinit: the L∞-optimal pose",
    "colmap": "COLMAP's row, kept as stored and certified",
    "colmap_outside_region": "COLMAP's row, kept as stored, not certified",
    "demoted": "COLMAP's row, stored as DEGENERATE (certify --demote inconsistent)",
    "repaired": "written by certinit: the kept matches and their certified pose (certify --repair)",
    None: "COLMAP's row, not written",
}

PAIR_KEYS = ("pair_id", "image_name1", "image_name2", "status", "upper_bound_px", "lower_bound_px", "gap_px",
             "upper_bound_rad", "lower_bound_rad", "region", "rotation_extent_deg", "translation_extent_deg",
             "rotation_extent_achieved_deg", "translation_extent_achieved_deg", "rotation_extent_capped",
             "translation_extent_capped", "extents_complete", "region_pinned", "geometry_written", "written_pose",
             "geometry_certified", "row", "why_not_written",
             "num_used", "num_dropped", "seconds", "reason")


def _region(r: Dict[str, Any]) -> str:
    """``bounded`` (both extents are bounds), ``not bounded`` (the search never bounded it: 180° in the table),
    ``partly bounded`` (one of them), or ``none`` (no region: INCONSISTENT, SKIPPED, FAILED)."""
    ro, tr = r.get("rotation_extent_deg"), r.get("translation_extent_deg")
    if ro is None and tr is None:
        return "none"
    b = (extent_bounded(ro), extent_bounded(tr))
    return "bounded" if all(b) else ("partly bounded" if any(b) else NOT_BOUNDED)


def pair_record(r: Dict[str, Any]) -> Dict[str, Any]:
    """One certificate row as the per-pair account of ``report --json`` and ``certify --json``: its status,
    bounds (px and rad), extents (degrees; None where the region was not bounded, ``region`` says which), whether
    its geometry is (or, in a dry run, would be) written, what its row holds (``row``, ``written_pose``) and why
    not written (``why_not_written``: the certificate's reason; None when certinit wrote the row)."""
    out = {k: r.get(k) for k in PAIR_KEYS}
    for k in ("rotation_extent_deg", "translation_extent_deg"):
        if not extent_bounded(out[k]):
            out[k] = None  # no number stands for "not bounded"
    out["region"] = _region(r)
    # a demoted row (certify --demote) is COLMAP's with its config changed: no geometry certinit wrote
    out["geometry_written"] = bool(r.get("geometry_written")) and r.get("written_pose") != "demoted"
    out["geometry_certified"] = None if r.get("geometry_certified") is None else bool(r.get("geometry_certified"))
    out["region_pinned"] = None if r.get("region_pinned") is None else bool(r.get("region_pinned"))
    for k in ("rotation_extent_capped", "translation_extent_capped", "extents_complete"):
        out[k] = None if r.get(k) is None else bool(r.get(k))
    wp = r.get("written_pose")
    out["row"] = ROW_WORDS.get(wp if wp in ROW_WORDS else None, str(wp))
    out["why_not_written"] = None if out["geometry_written"] else (r.get("reason") or "")
    return out


def _status_distributions(members: List[Dict[str, Any]], status: str) -> Dict[str, Any]:
    """The distributions of one status's pairs: none mixes statuses, none has a meaningless entry."""
    ub = [r.get("upper_bound_px") for r in members]
    d: Dict[str, Any] = {"upper_bound_px": _dist(ub),
                         "upper_bound_rad": _dist([r.get("upper_bound_rad") for r in members]),
                         "seconds": _dist([r.get("seconds") for r in members]),
                         "num_used": _dist([r.get("num_used") for r in members])}
    gapped = [r for r in members if has_gap(r)]
    if gapped:
        d["lower_bound_px"] = _dist([r.get("lower_bound_px") for r in gapped])
        d["gap_px"] = _dist([r.get("gap_px") for r in gapped])
        d["relative_gap"] = _dist([(r["gap_rad"] / r["upper_bound_rad"]) if r.get("upper_bound_rad") else None
                                   for r in gapped if r.get("gap_rad") is not None])
    if CertificateStatus.of(status) is CertificateStatus.AMBIGUOUS:
        d["witness_cost_over_ub"] = _dist([_witness_ratio(r) for r in members])
    # extents only where they are bounds (a region the search never bounded is stored as 180°, which is no number)
    d["rotation_extent_deg"] = _dist([v for v in (r.get("rotation_extent_deg") for r in members)
                                      if extent_bounded(v)])
    d["translation_extent_deg"] = _dist([v for v in (r.get("translation_extent_deg") for r in members)
                                         if extent_bounded(v)])
    # the extent stage's achieved extents (certify --extents): how far poses of error ≤ L were found
    d["rotation_extent_achieved_deg"] = _dist([r.get("rotation_extent_achieved_deg") for r in members])
    d["translation_extent_achieved_deg"] = _dist([r.get("translation_extent_achieved_deg") for r in members])
    return {k: v for k, v in d.items() if v is not None}


def _ambiguous_badness(r: Dict[str, Any]) -> tuple:
    """Sort key of AMBIGUOUS rows, worst first: rows with the extent stage's numbers by how far their region
    reaches (rotation, or baseline direction / 5), the others after them by witness cost / UB."""
    ar, at = r.get("rotation_extent_achieved_deg"), r.get("translation_extent_achieved_deg")
    if ar is not None and at is not None:
        return (0, -max(ar, at / 5))
    return (1, _witness_ratio(r))


def _witness_ratio(r: Dict[str, Any]) -> float:
    w, ub = r.get("witness_cost_rad"), r.get("upper_bound_rad")
    return w / ub if w is not None and ub and math.isfinite(w) else math.inf


def _why_class(r: Dict[str, Any]) -> str:
    """A pair's row in a few words: what was written, or the kind of reason it was not."""
    wp = r.get("written_pose")
    if wp == "demoted":
        return "demoted to DEGENERATE (--demote inconsistent)"
    if r.get("geometry_written"):
        return f"written ({wp or 'linf'})"
    if wp == "colmap":
        return "COLMAP's row kept as certified"
    if wp == "colmap_outside_region":
        return "COLMAP's row kept, not certified (it fits better, outside the region)"
    reason = r.get("reason") or ""
    for prefix, words in (("UB ", "not written: UB above τ"), ("region not pinned", "not written: region not "
                          "pinned down"), ("ambiguous", "not written: ambiguous"), ("inconsistent", "not written: "
                          "inconsistent"), ("gap not reached", "not written: at a limit")):
        if reason.startswith(prefix):
            return words
    return "not written" + (f": {reason}" if reason else "")


def summarize(rows: List[Dict[str, Any]], *, worst: int = 10) -> Dict[str, Any]:
    """Counts by status, per-status distributions (px, rad, extents), the worst pairs of each status and every
    pair's account (``pairs``: :func:`pair_record`)."""
    by_status = {s: 0 for s in ALL_STATUS_NAMES}
    for r in rows:
        by_status[r["status"]] = by_status.get(r["status"], 0) + 1
    eng = [r for r in rows if r.get("upper_bound_rad") is not None]
    keys = ("pair_id", "image_name1", "image_name2", "status", "upper_bound_px", "lower_bound_px", "gap_px",
            "upper_bound_rad", "lower_bound_rad", "rotation_extent_deg", "translation_extent_deg",
            "rotation_extent_achieved_deg", "translation_extent_achieved_deg", "extents_complete",
            "geometry_written", "written_pose", "geometry_certified", "num_used", "num_dropped", "seconds", "reason")
    worst_ub = sorted(eng, key=lambda r: -r["upper_bound_px"])[:worst]
    # written OPTIMAL geometries only: under --write all other statuses are written too, and they are listed in
    # their own sections already (this list must not repeat the INCONSISTENT one)
    written = [r for r in eng
               if r.get("geometry_written") and CertificateStatus.of(r["status"]) is CertificateStatus.OPTIMAL]
    worst_written = sorted(written, key=lambda r: -r["upper_bound_px"])[:worst]
    not_ok = [r for r in rows if CertificateStatus.of(r["status"]) is not CertificateStatus.OPTIMAL]
    # The worst pairs of each status, by what makes a pair of that status bad. AMBIGUOUS: the farthest-reaching
    # region (the extent stage's poses found), or without the stage the witness that fits best against the
    # returned pose (witness cost / UB, smallest first). INCONSISTENT: the best pose found farthest above τ (the
    # lower bound of an INCONSISTENT pair is τ itself). OPTIMAL: the widest region.
    badness = {
        CertificateStatus.OPTIMAL.name: lambda r: -max(r.get("rotation_extent_deg") or 0.0,
                                                       (r.get("translation_extent_deg") or 0.0) / 5),
        CertificateStatus.AMBIGUOUS.name: _ambiguous_badness,
        CertificateStatus.INCONSISTENT.name: lambda r: -(r.get("upper_bound_px") or 0.0),
    }
    worst_by_status: Dict[str, List[Dict[str, Any]]] = {}
    distributions: Dict[str, Dict[str, Any]] = {}
    rows_by_status: Dict[str, Dict[str, int]] = {}
    for st in [s for s in ALL_STATUS_NAMES if by_status.get(s)] + sorted(set(by_status) - set(ALL_STATUS_NAMES)):
        members = [r for r in rows if r["status"] == st]
        if not members:
            continue
        key = badness.get(st, lambda r: -(r.get("upper_bound_px") or 0.0))
        worst_by_status[st] = [{k: r.get(k) for k in keys} for r in sorted(members, key=key)[:max(worst, 0)]]
        distributions[st] = _status_distributions(members, st)
        counts: Dict[str, int] = {}
        for r in members:
            counts[_why_class(r)] = counts.get(_why_class(r), 0) + 1
        rows_by_status[st] = counts
    ambiguous = [r for r in rows if CertificateStatus.of(r["status"]) is CertificateStatus.AMBIGUOUS]
    return {
        "pairs": len(rows),
        "by_status": by_status,
        # AMBIGUOUS pairs whose witness came after the gap was closed (the region bounded again, the extent stage):
        # their lower bound is a certified one
        "ambiguous_with_lower_bound": sum(1 for r in ambiguous if (r.get("lower_bound_rad") or 0.0) > 0.0),
        # of them, those whose gap the search closed (the default; certify --decide-only stops at the witness)
        "ambiguous_gap_reached": sum(1 for r in ambiguous if r.get("gap_reached")),
        "geometries_written": sum(1 for r in rows if r.get("geometry_written") and r.get("written_pose") != "demoted"),
        "demoted": sum(1 for r in rows if r.get("written_pose") == "demoted"),
        "correspondences_used": int(sum(r.get("num_used") or 0 for r in rows)),
        "correspondences_dropped": int(sum(r.get("num_dropped") or 0 for r in rows)),
        "distributions": distributions,
        "rows_by_status": rows_by_status,
        "worst_upper_bound": [{k: r.get(k) for k in keys} for r in worst_ub],
        "worst_written_upper_bound": [{k: r.get(k) for k in keys} for r in worst_written],
        "not_optimal": [{k: r.get(k) for k in keys} for r in not_ok[:max(worst, 0)]],
        "worst_by_status": worst_by_status,
        "not_written": sum(1 for r in rows if not r.get("geometry_written") or r.get("written_pose") == "demoted"),
        "written_pose": written_pose_summary(rows),
        "certinit_versions": sorted({str(r.get("certinit_version")) for r in rows}),
        "settings": sorted({r.get("settings") for r in rows}),
        "per_pair": [pair_record(r) for r in rows],
        "outlier_sets": [outlier_record(r) for r in rows if r.get("outlier_status")],
    }


def outlier_record(r: Dict[str, Any]) -> Dict[str, Any]:
    """A row's outlier search (``certify --max-outliers``, docs/method.md §10): the kept count, the proven bound, the
    removed matches (keypoint indices, stored order) with their errors at the kept set's pose (pixels and radians,
    worst first), the kept set's certificate."""
    try:
        removed = json.loads(r.get("removed_json") or "[]")
    except ValueError:
        removed = []
    return {k: r.get(k) for k in ("pair_id", "image_name1", "image_name2", "status", "num_used", "outlier_status",
                                  "max_outliers", "outliers", "kept", "max_inliers_bound", "kept_status",
                                  "kept_upper_bound_px", "kept_lower_bound_px", "outlier_seconds")} | {
        "removed": removed}


def outlier_line(o: Dict[str, Any], *, at_most: int = 8) -> str:
    """One pair's outlier search in words: what was kept, what is proven, which matches were removed."""
    bound = o.get("max_inliers_bound")
    st = o.get("outlier_status")
    if st == CertificateStatus.OPTIMAL.name:
        proof = f"proven: no pose fits more than {bound}"
    elif st == CertificateStatus.INCONSISTENT.name:
        proof = f"proven: no pose fits all but {o.get('max_outliers')} (at most {bound})"
    else:
        proof = f"{st}: no pose fits more than {bound} (bound reached within the budget)"
    rem = o.get("removed") or []
    shown = ", ".join(f"{m['match'][0]}→{m['match'][1]} "
                      + (f"{m['error_px']:.1f} px" if m.get("error_px") is not None else "behind a camera")
                      for m in rem[:at_most])
    more = f" and {len(rem) - at_most} more" if len(rem) > at_most else ""
    kept = ""
    if o.get("kept_status"):
        kept = (f"; kept set {o['kept_status']} UB {_px(o.get('kept_upper_bound_px'))} "
                f"LB {_px(o.get('kept_lower_bound_px'))}")
    return (f"  {o['image_name1']} {o['image_name2']}: kept {o.get('kept')} of {o.get('num_used')} within τ ({proof}); "
            f"removed {o.get('outliers')}: {shown or 'none'}{more}{kept}")


def pairs_account(rows: List[Dict[str, Any]], *, dry_run: bool) -> Dict[str, Any]:
    """``certify --json``: every selected pair's :func:`pair_record` (``dry_run``: ``geometry_written`` says
    whether certify *would* write it), with the counts by status and by what the rows hold."""
    recs = [pair_record(r) for r in rows]
    by_row: Dict[str, int] = {}
    for rec in recs:
        by_row[rec["row"]] = by_row.get(rec["row"], 0) + 1
    by_status: Dict[str, int] = {}
    for rec in recs:
        by_status[rec["status"]] = by_status.get(rec["status"], 0) + 1
    return {"dry_run": bool(dry_run), "pairs": len(recs), "by_status": by_status,
            "geometries_written": sum(1 for rec in recs if rec["geometry_written"]), "by_row": by_row,
            "per_pair": recs}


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


_DIST_ROWS = (("upper_bound_px", "upper bound [px]", 1, "{:11.4f}"),
              ("upper_bound_rad", "upper bnd [mrad]", 1e3, "{:11.4f}"),
              ("lower_bound_px", "lower bound [px]", 1, "{:11.4f}"),
              ("gap_px", "gap [px]", 1, "{:11.2e}"),
              ("relative_gap", "relative gap", 1, "{:11.2e}"),
              ("witness_cost_over_ub", "witness cost/UB", 1, "{:11.3f}"),
              ("rotation_extent_deg", "rot. extent [deg]", 1, "{:11.3f}"),
              ("translation_extent_deg", "base. extent[deg]", 1, "{:11.3f}"),
              ("rotation_extent_achieved_deg", "rot. reached[deg]", 1, "{:11.3f}"),
              ("translation_extent_achieved_deg", "base.reached[deg]", 1, "{:11.3f}"),
              ("seconds", "seconds", 1, "{:11.3f}"))

_WORST_BY = {CertificateStatus.OPTIMAL.name: "by region (widest first)",
             CertificateStatus.AMBIGUOUS.name: "by how far the region reaches (widest first; else witness cost / UB)",
             CertificateStatus.INCONSISTENT.name: "by upper bound"}


def _pair_line(r: Dict[str, Any]) -> str:
    ext = ""
    if r.get("rotation_extent_deg") is not None or r.get("translation_extent_deg") is not None:
        ro, tr = r.get("rotation_extent_deg"), r.get("translation_extent_deg")
        ext = (f", region {NOT_BOUNDED}" if not (extent_bounded(ro) or extent_bounded(tr))
               else f", region {fmt_extent(ro)} / {fmt_extent(tr)}")
        ar, at = r.get("rotation_extent_achieved_deg"), r.get("translation_extent_achieved_deg")
        if ar is not None and at is not None:
            ext += f" (poses found {ar:.2f}° / {at:.2f}° away" + (
                "" if r.get("extents_complete") else "; not refined to the tolerance within its budget") + ")"
    head = f"  {r['image_name1']} {r['image_name2']}: UB {_px(r['upper_bound_px'])}"
    if has_gap(r) or CertificateStatus.of(r["status"]) is CertificateStatus.INCONSISTENT:
        head += f" LB {_px(r['lower_bound_px'])}"
    tail = _why_class(r)
    if not r.get("geometry_written") and r.get("reason"):
        tail = f"{tail.split(':')[0]}: {r['reason']}"
    return f"{head}{ext}; {tail}"


def format_text(s: Dict[str, Any]) -> str:
    """The text report: counts, then a section for every status present (what its rows hold, its own
    distributions, its worst pairs), the written poses, and the written geometries with the largest UB."""
    nw = s["geometries_written"]
    lines = [f"{s['pairs']} certificate(s); {nw} {'geometry' if nw == 1 else 'geometries'} written by certinit, "
             f"{s['not_written']} not written"
             + (f" ({s['demoted']} of them demoted to DEGENERATE)" if s.get("demoted") else "")
             + f"; {s['correspondences_used']} correspondences used, "
             f"{s['correspondences_dropped']} dropped"]
    lines.append("by status: " + ", ".join(f"{k} {v}" for k, v in s["by_status"].items()
                                           if v or CertificateStatus.of(k) is CertificateStatus.OPTIMAL))
    hdr = "  " + " " * 17 + " ".join(f"{k:>11}" for k in ("min", "median", "p90", "p99", "max"))
    for st, n in s["by_status"].items():
        if not n:
            if CertificateStatus.of(st) is CertificateStatus.OPTIMAL:
                lines += ["", "OPTIMAL (0): no pair certified optimal"]
            continue
        rows_here = s.get("rows_by_status", {}).get(st, {})
        lines.append("")
        lines.append(f"{st} ({n}): {STATUS_WORDS.get(st, '')}")
        if rows_here:
            lines.append("  rows: " + ", ".join(f"{v} {k}" for k, v in sorted(rows_here.items(),
                                                                            key=lambda kv: -kv[1])))
        d = s["distributions"].get(st) or {}
        if any(d.get(name) for name, *_ in _DIST_ROWS):
            lines.append(hdr)
        for name, label, scale, fmt in _DIST_ROWS:
            v = d.get(name)
            if v:
                left = n - v["count"] if name.endswith("extent_deg") else 0
                lines.append(f"  {label:<17}" + " ".join(fmt.format(v[f'p{p}'] * scale) for p in PERCENTILES)
                             + (f"  ({left} not bounded, left out)" if left > 0 else ""))
        if CertificateStatus.of(st) is CertificateStatus.AMBIGUOUS:
            g = s.get("ambiguous_gap_reached", 0)
            stopped = n - g
            gaps = ("lower bounds certified, the gap closed" if not stopped else
                    f"{stopped} stopped at the witness (certify --decide-only, or a run before the gap was closed by "
                    "default): their lower bound is what was proven by then and is left out above"
                    + (f"; {g} with the gap closed" if g else ""))
            lines.append(f"  ({gaps}; "
                         + ("extents from the extent stage: proven bounds, and how far poses of error ≤ L were "
                            "found ('reached')" if d.get("rotation_extent_achieved_deg") else
                            "an extent, where bounded, bounds what the search had not excluded when it stopped")
                         + ")")
        members = s.get("worst_by_status", {}).get(st, [])
        if members:
            by = _WORST_BY.get(st, "by upper bound")
            lines.append(f"  worst {len(members)} {by}:" if len(members) < n else f"  all {n} {by}:")
            for r in members:
                lines.append("  " + _pair_line(r))
    wp = s.get("written_pose")
    if wp and sum(wp["counts"].values()):
        c = wp["counts"]
        lines.append("")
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
    outs = s.get("outlier_sets") or []
    if outs:
        lines.append("")
        lines.append(f"outlier sets (certify --max-outliers, docs/method.md §10): {len(outs)} pair(s); the largest "
                     "set of matches some pose fits within τ, the removed matches (keypoint indices) with their "
                     "errors at that pose:")
        for o in outs:
            lines.append(outlier_line(o))
    ww = s.get("worst_written_upper_bound") or []
    if ww:
        lines.append("")
        lines.append(f"the {len(ww)} written OPTIMAL geometr{'y' if len(ww) == 1 else 'ies'} with the largest upper "
                     "bound:")
        for r in ww:
            lines.append(f"  {r['image_name1']} {r['image_name2']}: UB {r['upper_bound_px']:.3f} px "
                         f"LB {r['lower_bound_px']:.3f} px ({r['num_used']} corr., {r['seconds']:.2f} s)")
    return "\n".join(lines)


def _px(v: Optional[float]) -> str:
    return "?" if v is None else f"{v:.2f} px"


#: the columns the CSV adds after every certificate column: the per-pair account (:func:`pair_record`)
CSV_ACCOUNT_COLUMNS = ("region", "row", "why_not_written")


def write_csv(rows: List[Dict[str, Any]], fh) -> None:
    """Every certificate row with all its columns, then ``region``, ``row`` and ``why_not_written``."""
    w = csv.writer(fh)
    w.writerow(list(CERT_COLUMN_NAMES) + list(CSV_ACCOUNT_COLUMNS))
    for r in rows:
        rec = pair_record(r)
        w.writerow([r.get(c) for c in CERT_COLUMN_NAMES] + [rec[c] for c in CSV_ACCOUNT_COLUMNS])


def to_json(s: Dict[str, Any]) -> str:
    return json.dumps(s, indent=2, sort_keys=False)
