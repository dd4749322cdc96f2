"""An audit's result and how it is reported: the summary (cumulative buckets, the worst items), the terminal
table, JSON and CSV."""

from __future__ import annotations

import csv
import datetime as _dt
import json
import math
import os
from dataclasses import dataclass
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from ..certificate import CertificateStatus
from ..colmap import audit_table
from .._version import __version__
from .item import BUCKETS, AuditItem, AuditSettings


@dataclass
class AuditResult:
    database: str
    model: str
    settings: AuditSettings
    pairs: List[AuditItem]
    images: List[AuditItem]
    excluded_pairs: Dict[str, int]  #: reason -> number of candidate pairs not audited
    elapsed_s: float
    rows_written: int = 0
    interrupted: bool = False

    @property
    def items(self) -> List[AuditItem]:
        return self.pairs + self.images

    def exceeding(self, ratio: float) -> List[AuditItem]:
        """Audited items whose ratio is above ``ratio``."""
        return [it for it in self.items if it.ratio is not None and it.ratio > ratio]

    def summary(self, *, worst: int = 10) -> Dict[str, Any]:
        return summarize(self, worst=worst)


# --------------------------------------------------------------------------------------
# summary, table, files
# --------------------------------------------------------------------------------------
def _item_summary(it: AuditItem) -> Dict[str, Any]:
    return {"kind": it.kind, "item_id": it.item_id, "name": it.label, "image_name1": it.name1,
            "image_name2": it.name2, "status": it.status, "ratio": it.ratio, "model_error_rad": it.model_error_rad,
            "lower_bound_rad": it.lower_bound_rad, "upper_bound_rad": it.upper_bound_rad,
            "excess_rad": it.excess_rad, "model_error_px": it.model_error_px, "lower_bound_px": it.lower_bound_px,
            "upper_bound_px": it.upper_bound_px, "excess_px": it.excess_px,
            "rotation_in_region": it.rotation_in_region, "rotation_best_rad": it.rotation_best_rad,
            "region_threshold_rad": it.region_threshold_rad, "rotation_to_optimum_deg": it.rotation_to_optimum_deg,
            "reason": it.reason, "certificate_status": it.certificate_status,
            "certify_max_error_px": it.certify_max_error_px, "worst_match_index": it.worst_match_index,
            "worst_keypoint1": it.worst_keypoint1, "worst_keypoint2": it.worst_keypoint2,
            "worst_error_px": it.worst_error_px, "next_worst_error_px": it.next_worst_error_px}


def _counts(items: Sequence[AuditItem]) -> Dict[str, int]:
    """Cumulative counts: within_1pct ⊆ within_10pct ⊆ within_2x; above_2x; not_audited."""
    c = {"audited": 0, "within_1pct": 0, "within_10pct": 0, "within_2x": 0, "above_2x": 0, "not_audited": 0}
    for it in items:
        r = it.ratio
        if r is None:
            c["not_audited"] += 1
            continue
        c["audited"] += 1
        for name, lim in BUCKETS:
            if r <= lim:
                c[name] += 1
        if r > 2.0:
            c["above_2x"] += 1
    return c


def _region_counts(items: Sequence[AuditItem]) -> Dict[str, int]:
    return {"inside": sum(1 for it in items if it.rotation_in_region is True),
            "outside": sum(1 for it in items if it.rotation_in_region is False),
            "undecided": sum(1 for it in items if it.audited and it.rotation_in_region is None)}


def worst_first(items: Iterable[AuditItem]) -> List[AuditItem]:
    """The items that have a ratio, largest ratio first (stable: equal ratios keep their order)."""
    rated: List[Tuple[float, AuditItem]] = []
    for it in items:
        r = it.ratio
        if r is not None:
            rated.append((r, it))
    rated.sort(key=lambda p: -p[0])
    return [it for _, it in rated]


def summarize(result: AuditResult, *, worst: int = 10) -> Dict[str, Any]:
    """JSON-able summary: counts (cumulative buckets), the worst items by ratio, every item."""
    ranked = worst_first(result.items)
    return {
        "database": result.database,
        "model": result.model,
        "settings": result.settings.as_dict(),
        "elapsed_s": result.elapsed_s,
        "counts": {"pairs": _counts(result.pairs), "images": _counts(result.images),
                   "all": _counts(result.items)},
        # pairs (as before) and, separately, images
        "rotation_in_region": _region_counts(result.pairs),
        "image_rotation_in_region": _region_counts(result.images),
        "excluded_pairs": dict(result.excluded_pairs),
        "by_status": {s: sum(1 for it in result.items if it.status == s)
                      for s in sorted({it.status for it in result.items})},
        "worst": [_item_summary(it) for it in ranked[:max(0, worst)]],
        "not_audited": [_item_summary(it) for it in result.items if it.ratio is None],
        "items": [_item_summary(it) for it in result.items],
    }


def to_json(summary: Dict[str, Any]) -> str:
    def default(o):
        if isinstance(o, (np.floating, np.integer)):
            return o.item()
        if isinstance(o, np.bool_):
            return bool(o)
        raise TypeError(type(o).__name__)
    return json.dumps(summary, indent=2, default=default, allow_nan=True)


def write_csv(result: AuditResult, fh) -> None:
    """Every item with every ``certinit_audit`` column (header first)."""
    w = csv.writer(fh)
    w.writerow(audit_table.AUDIT_COLUMN_NAMES)
    key, version = result.settings.key(), __version__
    now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    for it in result.items:
        r = it.row(os.path.abspath(result.model), key, version)
        r.setdefault("created_at", now)  # the stored rows get theirs when written
        w.writerow(["" if r.get(c) is None else r.get(c) for c in audit_table.AUDIT_COLUMN_NAMES])


def _fmt(v: Optional[float], fmt: str, none: str = "-") -> str:
    return none if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def format_table(result: AuditResult, *, worst: int = 10) -> str:
    """The terminal summary: counts, then the worst items (ratio, model error vs [LB, UB] in px and mrad)."""
    s = summarize(result, worst=worst)
    lines = []
    for kind in ("pairs", "images"):
        c = s["counts"][kind]
        n = c["audited"] + c["not_audited"]
        if n == 0:
            continue
        lines.append(f"{kind}: {c['audited']} audited: within 1% of optimal {c['within_1pct']}, within 10% "
                     f"{c['within_10pct']}, within 2x {c['within_2x']}, above 2x {c['above_2x']}"
                     + (f"; {c['not_audited']} not audited" if c["not_audited"] else ""))
    for kind, items, rr in (("pair", result.pairs, s["rotation_in_region"]),
                            ("image", result.images, s["image_rotation_in_region"])):
        if items:
            lines.append(f"{kind} rotations in the near-optimal region (a pose with the rotation has error <= the "
                         f"region level UB*(1+{result.settings.region_tol:g}), the audit's own threshold, not "
                         f"certify's tau): inside {rr['inside']}, outside {rr['outside']}, "
                         f"undecided {rr['undecided']}")
    ranked = worst_first(result.items)[:worst]
    if ranked:
        lines.append(f"worst {len(ranked)} by ratio (model error / certified lower bound; 'audit': the status of "
                     "the audit's L-infinity certificate, 'certify': certify's verdict in certinit_certificates):")
        w = max(len(it.label) for it in ranked)
        lines.append(f"  {'kind':<5} {'item':<{w}} {'ratio':>8} {'model px':>9} {'LB px':>8} {'UB px':>8} "
                     f"{'model mrad':>10} {'rot deg':>8} {'region':>7} {'audit':<8} certify")
        for it in ranked:
            reg = {True: "in", False: "out", None: "-"}[it.rotation_in_region]
            lines.append(f"  {it.kind:<5} {it.label:<{w}} {_fmt(it.ratio, '8.3f'):>8} "
                         f"{_fmt(it.model_error_px, '9.3f'):>9} {_fmt(it.lower_bound_px, '8.3f'):>8} "
                         f"{_fmt(it.upper_bound_px, '8.3f'):>8} "
                         f"{_fmt(None if it.model_error_rad is None else it.model_error_rad * 1e3, '10.4f'):>10} "
                         f"{_fmt(it.rotation_to_optimum_deg, '8.3f'):>8} {reg:>7} {it.status:<8} "
                         f"{it.certificate_status or '-'}")
        lines.extend(_worst_match_lines([it for it in ranked if it.worst_match_index is not None]))
    lines.extend(_inconsistent_lines(result.pairs))
    bad = [it for it in result.items if it.ratio is None]
    if bad:
        lines.append(f"not audited ({len(bad)}):")
        for it in bad[:worst]:
            lines.append(f"  {it.kind} {it.label}: {it.status}: {it.reason}")
    if result.excluded_pairs:
        lines.append("pairs not selected: " + ", ".join(f"{v} {k}" for k, v in sorted(result.excluded_pairs.items())))
    return "\n".join(lines)


def _worst_match_lines(pairs: Sequence[AuditItem]) -> List[str]:
    """The match that sets each listed pair's model error, beside the largest error of the pair's other matches."""
    if not pairs:
        return []
    out = ["the worst match of each pair above under the model's pose (its index among the pair's used matches, as "
           "'certinit explain' numbers them, and keypoints), and the largest error of the pair's other matches:"]
    w = max(len(it.label) for it in pairs)
    for it in pairs:
        rest = (f"the other {it.num_used - 1} <= {_fmt(it.next_worst_error_px, '.3f', '?')} px"
                if it.next_worst_error_rad is not None else "no other match")
        out.append(f"  {it.label:<{w}} match #{it.worst_match_index} (keypoints {it.worst_keypoint1} <-> "
                   f"{it.worst_keypoint2}): {_fmt(it.worst_error_px, '.3f', '?')} px; {rest}")
    return out


def _inconsistent_lines(pairs: Sequence[AuditItem]) -> List[str]:
    """The audited pairs certify proved INCONSISTENT: the audit's certificate is the L-infinity optimum of the same
    inliers (status OPTIMAL when it reached its gap), whose lower bound is then at or above certify's τ."""
    inc = [it for it in pairs if CertificateStatus.of(it.certificate_status) is CertificateStatus.INCONSISTENT]
    if not inc:
        return []
    out = [f"{len(inc)} audited pair{'' if len(inc) == 1 else 's'} certify proved INCONSISTENT (no pose fits all "
           "their inliers within certify's tau; the audit's OPTIMAL only says its own L-infinity optimum is "
           "certified):"]
    w = max(len(it.label) for it in inc)
    for it in inc:
        tau = it.certify_max_error_px
        lb = it.lower_bound_px
        note = ""
        if tau is not None and lb is not None and lb < tau:
            note = " (below tau with the model's refined cameras)"
        out.append(f"  {it.label:<{w}} certify tau {_fmt(tau, 'g', '?')} px; audit LB {_fmt(lb, '.3f', '?')} px"
                   f"{note}, model error {_fmt(it.model_error_px, '.3f', '?')} px")
    return out
