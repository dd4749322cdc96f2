"""The record of ``certinit explain`` (:class:`PairExplanation`: verdict, phases, region sample, error profile) and
its two renderings, ``verdict.txt`` (:meth:`PairExplanation.text`) and ``explain.json``
(:meth:`PairExplanation.to_json`). :mod:`certinit.explain.run` fills it, :mod:`certinit.explain.plots` draws it; both
import it from here (and :mod:`certinit.explain` re-exports its names). Angles are radians unless ``_deg``/``_px``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

import numpy as np

from ..certificate import CertificateStatus
from ..bounds_view import extent_bounded, fmt_extent

#: correspondences listed (and drawn over the images) by default, worst first
DEFAULT_WORST = 10


@dataclass
class PhaseRow:
    """One subdivision depth of the search: cubes of half-side ``half_side_rad`` (radians).

    ``tested``: cube tests run at this depth (a cube tested again at a new level counts again); ``pruned``: the
    tests that excluded their cube; ``untested``: cubes kept and split without a test (coarse depths where the
    test is known to prune nothing); ``survived`` = tests that kept their cube + ``untested``: the cubes split into
    the next depth's (8 children each, before the next depth drops those outside the rotation ball)."""

    depth: int
    half_side_rad: float
    tested: int
    survived: int
    pruned: int
    volume_rad3: float
    """Rotation volume left after this depth, cubic radians (angle-axis): survived · (2·half_side)³."""
    seconds: float
    untested: int = 0


#: verdict.txt's explanation of the phase table, under it
PHASE_TABLE_WORDS = (
    "(tested: cube tests at this depth, a cube tested again at a new level counting again; pruned: tests that "
    "excluded their cube; untested: cubes split without a test, at coarse depths where the test prunes nothing; "
    "survived = tested − pruned + untested: the cubes split into the next depth; volume: survived · (2·half-side)³, "
    "the rotation volume still open)")


@dataclass
class RegionSample:
    """Boundary points of the certified region found by bisection, as offsets from the certified pose.

    ``rotation_offsets_rad`` (K, 3): ω = log(R · R*ᵀ), radians, for rotations R whose best translation has an
    exact L∞ error ≤ ``level_rad``; ``baseline_offsets_deg`` (K,): the angle (degrees) between that pose's
    baseline direction and the certified one; ``costs_rad`` (K,): the exact error reached."""

    level_rad: float
    rotation_offsets_rad: np.ndarray
    baseline_offsets_deg: np.ndarray
    baseline_dirs: np.ndarray
    """(K, 3) unit baseline directions (camera-2 centre in the camera-1 frame) of the sampled poses."""
    costs_rad: np.ndarray
    max_rotation_deg: float
    max_baseline_deg: float


@dataclass
class PairExplanation:
    """Everything ``certinit explain`` reports for one pair (angles in radians unless ``_deg``/``_px``)."""

    database: str
    pair_id: int
    image_id1: int
    image_id2: int
    name1: str
    name2: str
    config: str
    num_input: int
    num_used: int
    dropped: Dict[str, int]
    focal_px: float
    settings: Dict[str, Any]
    settings_source: str
    """"stored certificate" (the settings of the pair's row) or "defaults" (no row: certify's defaults)."""
    status: str
    verdict: str
    upper_bound_rad: float
    lower_bound_rad: float
    initial_upper_bound_rad: float
    max_error_rad: Optional[float]
    """τ, radians (None: no consistency test)."""
    region_level_rad: Optional[float]
    rotation_extent_deg: Optional[float]
    translation_extent_deg: Optional[float]
    region_pinned: bool
    ambiguous: bool
    witness_rotation_deg: Optional[float]
    witness_baseline_deg: Optional[float]
    witness_cost_rad: Optional[float]
    geometry_written_now: bool
    """Would ``certify`` (with these settings) write this pair's geometry."""
    not_written_reason: Optional[str]
    rotation_wxyz: List[float]
    translation: List[float]
    cubes: int
    seconds: float
    phases: List[PhaseRow]
    errors_rad: np.ndarray
    """(N,) exact error of each used correspondence under the certified pose, radians (matches order)."""
    matches: np.ndarray
    """(N, 2) uint32 keypoint indices (image_id1, image_id2) of the used correspondences."""
    points1_px: np.ndarray
    points2_px: np.ndarray
    stored: Optional[Dict[str, Any]] = None
    """The pair's certificate row as stored (a subset of columns), or None."""
    written_pose: Optional[str] = None
    """What certify's row would hold (certinit/written_pose.py): refined, colmap, colmap_outside_region, linf."""
    refined_error_rad: Optional[float] = None
    """Exact L∞ error of the refined pose (radians), ≤ L; None: no refinement."""
    refined_rms_rad: Optional[float] = None
    stored_error_rad: Optional[float] = None
    """Exact L∞ error of the row's stored pose (COLMAP's), radians; None: the row has none."""
    stored_rms_rad: Optional[float] = None
    agrees_with_stored: Optional[bool] = None
    region: Optional[RegionSample] = None
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    """(3, 3) certified rotation of cam2_from_cam1."""
    witness_rotation: Optional[np.ndarray] = None
    witness_translation: Optional[np.ndarray] = None
    files: List[str] = field(default_factory=list)
    outliers: Optional[Dict[str, Any]] = None
    """The outlier search (``--max-outliers``, docs/method.md §10), plain JSON types, or None: not run."""
    camera1: Any = None
    """pycolmap.Camera of image_id1 (for drawing; not in the JSON)."""
    camera2: Any = None

    # ------------------------------------------------------------------------------------------
    @property
    def pose_words(self) -> str:
        """What the returned pose is: "the certified pose" (OPTIMAL) or "the best pose found" (any other status:
        INCONSISTENT has no certified pose, AMBIGUOUS and a limit no certified optimum)."""
        optimal = CertificateStatus.of(self.status) is CertificateStatus.OPTIMAL
        return "the certified pose" if optimal else "the best pose found"

    def px(self, angle_rad: Optional[float]) -> Optional[float]:
        """An angle (radians) as pixels on the image plane of focal length ``focal_px``: tan(angle)·f."""
        if angle_rad is None or not math.isfinite(angle_rad):
            return None
        return math.tan(angle_rad) * self.focal_px

    @property
    def worst_order(self) -> np.ndarray:
        """Indices of the used correspondences, largest error first."""
        return np.argsort(-self.errors_rad, kind="stable")

    def worst(self, n: int = DEFAULT_WORST) -> List[Dict[str, Any]]:
        """The ``n`` worst correspondences: keypoint indices, pixel positions and errors (rad, px)."""
        rows = []
        for i in self.worst_order[:n]:
            e = float(self.errors_rad[i])
            rows.append({"index": int(i), "keypoint1": int(self.matches[i, 0]), "keypoint2": int(self.matches[i, 1]),
                         "xy1_px": [float(v) for v in self.points1_px[i]],
                         "xy2_px": [float(v) for v in self.points2_px[i]],
                         "error_rad": e, "error_px": self.px(e)})
        return rows

    def to_json(self, worst: int = DEFAULT_WORST) -> Dict[str, Any]:
        """The explanation as plain JSON types (per-correspondence arrays included)."""
        px = self.px
        d: Dict[str, Any] = {
            "database": self.database, "pair_id": self.pair_id, "image_id1": self.image_id1,
            "image_id2": self.image_id2, "image_name1": self.name1, "image_name2": self.name2,
            "config": self.config, "num_input": self.num_input, "num_used": self.num_used, "dropped": self.dropped,
            "focal_px": self.focal_px, "settings": self.settings, "settings_source": self.settings_source,
            "status": self.status, "verdict": self.verdict,
            "upper_bound_rad": self.upper_bound_rad, "lower_bound_rad": self.lower_bound_rad,
            "upper_bound_px": px(self.upper_bound_rad), "lower_bound_px": px(self.lower_bound_rad),
            "initial_upper_bound_rad": self.initial_upper_bound_rad, "max_error_rad": self.max_error_rad,
            "region_level_rad": self.region_level_rad, "rotation_extent_deg": self.rotation_extent_deg,
            "translation_extent_deg": self.translation_extent_deg, "region_pinned": self.region_pinned,
            "ambiguous": self.ambiguous, "witness_rotation_deg": self.witness_rotation_deg,
            "witness_baseline_deg": self.witness_baseline_deg, "witness_cost_rad": self.witness_cost_rad,
            "geometry_written_now": self.geometry_written_now, "not_written_reason": self.not_written_reason,
            "written_pose": self.written_pose, "refined_error_rad": self.refined_error_rad,
            "refined_rms_residual_rad": self.refined_rms_rad, "stored_error_rad": self.stored_error_rad,
            "stored_rms_residual_rad": self.stored_rms_rad,
            "cam2_from_cam1": {"qw_qx_qy_qz": self.rotation_wxyz, "t": self.translation},
            "cubes": self.cubes, "seconds": self.seconds,
            "phases": [dataclasses.asdict(p) for p in self.phases],
            "errors_rad": [float(e) for e in self.errors_rad],
            "worst": self.worst(worst),
            "stored": self.stored, "agrees_with_stored": self.agrees_with_stored,
            "files": self.files,
            "outliers": self.outliers,
        }
        if self.region is not None:
            r = self.region
            d["region_sample"] = {
                "level_rad": r.level_rad, "num_points": int(len(r.costs_rad)),
                "max_rotation_deg": r.max_rotation_deg, "max_baseline_deg": r.max_baseline_deg,
                "rotation_offsets_rad": r.rotation_offsets_rad.tolist(),
                "baseline_offsets_deg": r.baseline_offsets_deg.tolist()}
        return d

    def text(self, worst: int = DEFAULT_WORST) -> str:
        """The human-readable report (``verdict.txt``)."""
        px = self.px

        def fpx(a: Optional[float]) -> str:
            v = px(a)
            return "n/a" if v is None else f"{v:.3f} px"

        lines = [f"pair {self.name1} {self.name2} (image ids {self.image_id1} < {self.image_id2}, "
                 f"pair_id {self.pair_id}, COLMAP config {self.config})",
                 f"{self.status}: {self.verdict}", ""]
        drop = ", ".join(f"{k} {v}" for k, v in sorted(self.dropped.items())) or "none"
        lines.append(f"correspondences: {self.num_input} inlier matches read, {self.num_used} used "
                     f"(dropped: {drop}); f = {self.focal_px:.1f} px")
        lines.append(f"bounds: UB {fpx(self.upper_bound_rad)} ({self.upper_bound_rad * 1e3:.4f} mrad), "
                     f"LB {fpx(self.lower_bound_rad)} ({self.lower_bound_rad * 1e3:.4f} mrad); "
                     f"starting pose {fpx(self.initial_upper_bound_rad)}")
        if self.max_error_rad is not None:
            lines.append(f"tau (--max-error-px) {fpx(self.max_error_rad)}")
        rot_ok, tr_ok = extent_bounded(self.rotation_extent_deg), extent_bounded(self.translation_extent_deg)
        if self.region_level_rad is not None and not (rot_ok or tr_ok):
            lines.append(f"region at L = {fpx(self.region_level_rad)}: not bounded"
                         + (" (the search stopped at the witness below instead of bounding it)" if self.ambiguous
                            else ""))
        elif self.region_level_rad is not None:
            lines.append(f"certified region at L = {fpx(self.region_level_rad)}: rotation "
                         + (f"within {fmt_extent(self.rotation_extent_deg, '.3f')}" if rot_ok else "not bounded")
                         + ", baseline direction "
                         + (f"within {fmt_extent(self.translation_extent_deg, '.3f')}" if tr_ok else "not bounded")
                         + " of the certified pose"
                         + (" (pinned down)" if self.region_pinned else " (not pinned down)"))
        if self.region is not None and len(self.region.costs_rad):
            lines.append(f"region sample: {len(self.region.costs_rad)} boundary poses found, up to "
                         f"{self.region.max_rotation_deg:.3f}° in rotation and {self.region.max_baseline_deg:.3f}° in "
                         "baseline direction away (achieved poses: inner bounds on the extents)")
        if self.witness_rotation_deg is not None:
            lines.append(f"witness: {fmt_deg(self.witness_rotation_deg)} in rotation, "
                         f"{fmt_deg(self.witness_baseline_deg)} in baseline direction away, error "
                         f"{fpx(self.witness_cost_rad)}")
        lines.append(f"written by certify with these settings: {'yes' if self.geometry_written_now else 'no'}"
                     + (f" ({self.not_written_reason})" if self.not_written_reason else ""))
        if self.written_pose is not None:
            lines.append(f"the row would hold: {WRITTEN_POSE_WORDS.get(self.written_pose, self.written_pose)}")
        if self.refined_error_rad is not None:
            lines.append(f"refined pose (robust least squares inside the region): L∞ error "
                         f"{fpx(self.refined_error_rad)} ≤ L, RMS residual {fpx(self.refined_rms_rad)}"
                         + ("" if self.stored_error_rad is None else
                            f"; the row's stored pose (COLMAP's): L∞ error {fpx(self.stored_error_rad)}, RMS "
                            f"residual {fpx(self.stored_rms_rad)}"))
        lines.append(f"search: {self.cubes} cubes in {len(self.phases)} phases, {self.seconds:.2f} s")
        lines.append("")
        lines.append("phase  half-side(rad)   tested   pruned  untested  survived  volume(rad^3)")
        for p in self.phases:
            lines.append(f"{p.depth:5d}  {p.half_side_rad:14.3e}  {p.tested:7d}  {p.pruned:7d}  {p.untested:8d}  "
                         f"{p.survived:8d}  {p.volume_rad3:12.3e}")
        lines.append(PHASE_TABLE_WORDS)
        lines.append("")
        lines.append(f"worst {min(worst, self.num_used)} correspondences (error under {self.pose_words}; #match "
                     "index, as in epipolar.png and explain.json's errors_rad):")
        for w in self.worst(worst):
            lines.append(f"  #{w['index']:<5d} kp {w['keypoint1']:>6d} ({w['xy1_px'][0]:8.2f},{w['xy1_px'][1]:8.2f}) "
                         f"<-> kp {w['keypoint2']:>6d} ({w['xy2_px'][0]:8.2f},{w['xy2_px'][1]:8.2f})  "
                         f"{fpx(w['error_rad'])}")
        if self.outliers is not None:
            o = self.outliers
            lines.append("")
            proof = {"OPTIMAL": f"proven: no pose fits more than {o['max_inliers_bound']}",
                     "INCONSISTENT": f"proven: no pose fits all but {o['max_outliers']} (at most "
                                     f"{o['max_inliers_bound']})"}.get(
                o["status"], f"{o['status']}: no pose fits more than {o['max_inliers_bound']}")
            lines.append(f"outlier search (docs/method.md §10): {o['kept']} of {self.num_used} correspondences fit one "
                         f"pose within tau ({proof}); removed {o['outliers']} (error under that pose):")
            for w in o["removed"]:
                x1, x2 = w["xy1_px"], w["xy2_px"]
                lines.append(f"  #{w['index']:<5d} kp {w['keypoint1']:>6d} ({x1[0]:8.2f},{x1[1]:8.2f}) "
                             f"<-> kp {w['keypoint2']:>6d} ({x2[0]:8.2f},{x2[1]:8.2f})  "
                             + (f"{w['error_px']:.3f} px" if w['error_px'] is not None else "behind a camera"))
            if o.get("kept_status"):
                lines.append(f"  the kept set's certificate: {o['kept_status']}, "
                             f"UB {_num(o['kept_upper_bound_px'], 'px')}, LB {_num(o['kept_lower_bound_px'], 'px')}")
        if self.stored is not None:
            lines.append("")
            s = self.stored
            lines.append(f"stored certificate: {s.get('status')}, UB {_num(s.get('upper_bound_px'), 'px')}, "
                         f"LB {_num(s.get('lower_bound_px'), 'px')}, geometry_written {s.get('geometry_written')}, "
                         f"created {s.get('created_at')}")
            if self.agrees_with_stored is False:
                lines.append("  the re-run differs from the stored certificate (status, or UB/LB beyond the gap): the "
                             "inputs or the certinit version changed since, or a time limit was hit")
        else:
            lines.append("")
            lines.append("no stored certificate for this pair: certified now, in memory, with certify's defaults")
        lines.append("(explain never writes to the database)")
        return "\n".join(lines) + "\n"


WRITTEN_POSE_WORDS = {
    "refined": "the refined pose (it fits the inliers better in least squares than the stored one)",
    "colmap": "COLMAP's stored pose, kept byte for byte and recorded as certified (inside the region, fits as well)",
    "colmap_outside_region": "COLMAP's stored pose, kept as it was and not certified (it fits better but lies "
                             "outside the certified region)",
    "linf": "the L∞-optimal pose (no refinement)",
}


def fmt_deg(v: Optional[float]) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.3f}°"


def _num(v: Any, unit: str) -> str:
    return "n/a" if v is None else f"{float(v):.3f} {unit}"
