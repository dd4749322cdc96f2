"""The certified initial pair of an incremental reconstruction: candidate pairs of a COLMAP database ranked by
the proven extents of their certified pose regions (:func:`choose_initial_pair`), the tightest one that passes
COLMAP's other criteria returned with its certified pose and the reason, plus every rejected candidate and why.
Frames and units: :mod:`certinit.reconstruct`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..certificate import FAILED_STATUS, SKIPPED_STATUS, CertificateStatus
from ..colmap import writer as dbw
from ..bounds_view import BoundsInPixels, extent_bounded, fmt_extent
from ..colmap.reader import (CERTIFIABLE_CONFIGS, BearingCache, PairCorrespondences, ProjectError, check_database,
                             pair_correspondences, pair_id_from_image_ids, read_project)
from .pair_geometry import certificate_rotation_region, triangulation_angles
from ..colmap.pairs import PairSpec, resolve_image
from ..relative_pose import DEFAULTS as ENGINE_DEFAULTS
from ..runner.pair import CertifySettings, certify_correspondences, pair_focal_px, refine_pair
from ..rotations import matrix_from_quat_wxyz

logger = logging.getLogger("certinit")

#: Settings for on-demand certification of candidates: a looser gap than ``certinit certify`` (the choice needs the
#: pose, the upper bound and the region, not a 1 % gap), the search going on past a witness to the gap
#: (``stop_if_ambiguous=False``) and the extent stage on (``bound_extents=True``) with the default cube budget
#: (50 000 cubes, at most 20 s), so that every consistent candidate, AMBIGUOUS ones included, has proven extents to
#: be ranked by, the same on every machine.
CHOOSER_SETTINGS = CertifySettings(gap_tol=0.05, time_limit_s=30.0, stop_if_ambiguous=False, bound_extents=True,
                                   extent_time_limit_s=20.0)  # the cube budget, not the clock, ends the stage


class NoInitialPairError(ProjectError):
    """No candidate pair with a bounded certified region passes the initial-pair criteria, even after COLMAP-style
    relaxation. ``summary``: why, in one short clause (for a summary line)."""

    exit_code = 1

    def __init__(self, message: str, summary: Optional[str] = None):
        super().__init__(message)
        self.summary = summary or message


# --------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------
@dataclass
class CandidatePair(BoundsInPixels):
    """One candidate pair, its certificate values and the verdict of the initial-pair criteria."""

    pair_id: int
    image_id1: int
    image_id2: int
    name1: str
    name2: str
    num_inliers: int  #: verified inlier matches stored in the database
    num_used: int = 0  #: valid, de-duplicated correspondences the certificate covers
    #: "database" (stored certificate), "certified" (in memory now; also a stored certificate without a bounded
    #: region, certified again) or "none"
    source: str = "none"
    status: Optional[str] = None  #: OPTIMAL | AMBIGUOUS | INCONSISTENT | TIME_LIMIT | ... | FAILED | SKIPPED
    upper_bound_rad: Optional[float] = None
    lower_bound_rad: Optional[float] = None
    focal_px: Optional[float] = None
    cam2_from_cam1: Any = None  #: pycolmap.Rigid3d, unit translation, stored order: the refined pose where there is one
    forward_motion: Optional[float] = None  #: |t_z| of the unit translation
    tri_angle_deg: Optional[float] = None  #: median triangulation angle, degrees
    #: proven rotation extent of the certified region, degrees (docs/method.md §8); None: not computed; 180: not
    #: bounded (:func:`certinit.bounds_view.extent_bounded`)
    rotation_extent_deg: Optional[float] = None
    translation_extent_deg: Optional[float] = None  #: the same for the baseline direction, degrees
    ambiguous: bool = False  #: a witness pose far from the certified one fits as well (status AMBIGUOUS or flag)
    rotation_volume: Optional[float] = None  #: rad³
    #: ``100 / (rotation extent / its threshold + baseline extent / its threshold + 0.001)`` for a bounded region,
    #: else None: the higher, the tighter the region
    score: Optional[float] = None
    rejected: Optional[str] = None  #: None: a candidate (passes COLMAP's criteria, region bounded); else the reasons
    #: a candidate whose region exceeds a threshold (or that has a witness): which extent, by how much; None: within
    beyond_thresholds: Optional[str] = None
    stored_status: Optional[str] = None  #: status of a stored certificate that was certified again (no bounded region)
    certificate: Any = None  #: RelativePoseCertificate when certified in memory
    seconds: float = 0.0

    @property
    def is_ambiguous(self) -> bool:
        """Status AMBIGUOUS or the ``ambiguous`` flag (an engine that certified to the gap may report either)."""
        return CertificateStatus.of(self.status) is CertificateStatus.AMBIGUOUS or self.ambiguous

    @property
    def region_bounded(self) -> bool:
        """Both proven extents of the certified region are bounds that say something (finite, < 180°)."""
        return extent_bounded(self.rotation_extent_deg) and extent_bounded(self.translation_extent_deg)

    @property
    def within_thresholds(self) -> bool:
        """A bounded region inside both thresholds, and no witness."""
        return self.region_bounded and self.beyond_thresholds is None and self.score is not None

    def extents_text(self) -> str:
        """``0.812 deg / 3.10 deg`` (rotation / baseline direction), ``not bounded`` or ``not computed`` each."""
        return (f"{fmt_extent(self.rotation_extent_deg, '.3f', unit=' deg')} / "
                f"{fmt_extent(self.translation_extent_deg, '.2f', unit=' deg')}")

    def line(self) -> str:
        def f(x, fmt):
            return "-" if x is None else format(x, fmt)
        if self.rejected is not None:
            verdict = f"rejected: {self.rejected}"
        elif self.beyond_thresholds is not None:
            verdict = f"candidate, beyond the thresholds: {self.beyond_thresholds}"
        else:
            verdict = "candidate, within the thresholds"
        amb = ", ambiguous" if self.ambiguous and CertificateStatus.of(self.status) is not CertificateStatus.AMBIGUOUS \
            else ""
        return (f"{self.name1} {self.name2}: {self.num_used}/{self.num_inliers} corr, {self.status}{amb}, "
                f"UB {f(self.upper_bound_px, '.3f')} px, region {self.extents_text()},"
                f" tri {f(self.tri_angle_deg, '.1f')} deg,"
                f" |tz| {f(self.forward_motion, '.2f')}, score {f(self.score, '.1f')} ({verdict})")


@dataclass
class InitialPairChoice:
    """The chosen initial pair (stored order) with its certificate values and the full ranking."""

    pair: CandidatePair
    reason: str
    #: every candidate considered: those within the extent thresholds by score, then those beyond them by score,
    #: then the rejected ones
    ranking: List[CandidatePair]
    thresholds: Dict[str, float]  #: criteria finally applied (after any relaxation)
    relaxations: int  #: how many times the thresholds were relaxed (COLMAP-style halving)
    not_considered: int  #: pairs left out by the ``candidates`` limit or by the config/inlier pre-filter
    seconds: float
    requested: bool = False  #: the pair was requested (``pairs``) and is used although it fails a criterion

    @property
    def within_thresholds(self) -> bool:
        """The chosen pair's certified region lies within both extent thresholds."""
        return self.pair.rejected is None and self.pair.within_thresholds

    def describe(self) -> str:
        """The initialisation in one clause, e.g. ``kermit007.jpg kermit008.jpg, region 5.928 deg / 9.37 deg
        (rotation / baseline direction), the tightest candidate: none is within the 2 deg / 10 deg thresholds``."""
        c, th = self.pair, self.thresholds
        limits = f"{th['max_rotation_extent_deg']:g} deg / {th['max_translation_extent_deg']:g} deg thresholds"
        head = f"{c.name1} {c.name2}, region {c.extents_text()} (rotation / baseline direction)"
        if self.requested:
            return f"{head}, requested (fails: {c.rejected})"
        if self.within_thresholds:
            return f"{head}, within the {limits}"
        return f"{head}, the tightest candidate: none is within the {limits}"

    # convenience accessors -------------------------------------------------------------
    @property
    def image_id1(self) -> int:
        return self.pair.image_id1

    @property
    def image_id2(self) -> int:
        return self.pair.image_id2

    @property
    def name1(self) -> str:
        return self.pair.name1

    @property
    def name2(self) -> str:
        return self.pair.name2

    @property
    def pair_id(self) -> int:
        return self.pair.pair_id

    @property
    def cam2_from_cam1(self):
        return self.pair.cam2_from_cam1

    @property
    def upper_bound_rad(self) -> Optional[float]:
        return self.pair.upper_bound_rad

    @property
    def lower_bound_rad(self) -> Optional[float]:
        return self.pair.lower_bound_rad

    @property
    def gap_rad(self) -> Optional[float]:
        return self.pair.gap_rad

    @property
    def status(self) -> Optional[str]:
        return self.pair.status

    @property
    def rejected(self) -> List[CandidatePair]:
        return [c for c in self.ranking if c.rejected is not None]

    def __repr__(self) -> str:
        # one line: the full ranking (with every candidate's certificate) stays in .ranking
        c = self.pair
        ub = "?" if c.upper_bound_px is None else f"{c.upper_bound_px:.2f} px"
        score = "" if c.score is None else f", score {c.score:.1f}"
        return (f"InitialPairChoice({c.name1} {c.name2}, {c.status}, UB {ub}{score}, {len(self.ranking)} "
                f"candidate(s) ({len(self.rejected)} rejected), {self.seconds:.2f} s)")


# --------------------------------------------------------------------------------------
# --------------------------------------------------------------------------------------
def _certify_in_memory(pc: PairCorrespondences, settings: CertifySettings, focal_px: float,
                       threads: Optional[int]):
    # refined only where the pose can seed the map (a consistent candidate with a region): the refinement costs up
    # to a few tenths of a second a pair, and INCONSISTENT candidates are rejected anyway
    cert = certify_correspondences(pc, settings, focal_px=focal_px, threads=threads, refine=False)
    if (settings.refine and cert.status is not CertificateStatus.INCONSISTENT
            and math.isfinite(cert.region_level_rad)):
        cert = refine_pair(cert, pc)
    return cert


def _fill_geometry(c: CandidatePair, pc: PairCorrespondences, R: np.ndarray, t: np.ndarray) -> None:
    import pycolmap
    n = float(np.linalg.norm(t))
    t = t / n if n > 1e-12 else np.zeros(3)
    c.cam2_from_cam1 = pycolmap.Rigid3d(pycolmap.Rotation3d(np.asarray(R, float)), np.asarray(t, float))
    c.forward_motion = float(abs(t[2]))
    if pc.num_used:
        c.tri_angle_deg = float(np.degrees(np.median(triangulation_angles(R, t, pc.rays1, pc.rays2))))


def _stored_region_bounded(s: Dict[str, Any]) -> bool:
    return extent_bounded(s.get("rotation_extent_deg")) and extent_bounded(s.get("translation_extent_deg"))


def _fill_from_stored(c: CandidatePair, pc: PairCorrespondences, s: Dict[str, Any]) -> None:
    c.source, c.status = "database", s["status"]
    c.upper_bound_rad, c.lower_bound_rad = s["upper_bound_rad"], s["lower_bound_rad"]
    c.rotation_extent_deg = s.get("rotation_extent_deg")
    c.translation_extent_deg = s.get("translation_extent_deg")
    c.ambiguous = bool(s.get("ambiguous"))
    # the refined pose (the most accurate one the certificate vouches for) where the row has one
    q, t = ("rq", "rt") if s.get("rqw") is not None else ("q", "t")
    R = matrix_from_quat_wxyz([s[q + k] for k in "wxyz"])
    _fill_geometry(c, pc, R, np.array([s[t + k] for k in "xyz"], float))


def _fill_from_certificate(c: CandidatePair, pc: PairCorrespondences, cert: Any) -> None:
    c.source, c.status, c.certificate = "certified", cert.status.name, cert
    c.upper_bound_rad, c.lower_bound_rad = float(cert.upper_bound_rad), float(cert.lower_bound_rad)
    if cert.refined is not None:  # the most accurate pose the certificate vouches for
        _fill_geometry(c, pc, cert.refined.rotation, np.asarray(cert.refined.translation, float))
    else:
        _fill_geometry(c, pc, cert.rotation, np.asarray(cert.translation, float))
    c.rotation_volume = certificate_rotation_region(cert)[1]
    c.ambiguous = bool(cert.ambiguous)
    if math.isfinite(cert.rotation_extent_deg):
        c.rotation_extent_deg = float(cert.rotation_extent_deg)
        c.translation_extent_deg = float(cert.translation_extent_deg)
    # else no region (a limit ended the search before its region stage): extents not computed (None), never the
    # survivors' rotation spread, which is about the optimum's level, not the region's L = 1.5 × UB


def _judge(c: CandidatePair, th: Dict[str, float]) -> None:
    """Set ``c.rejected`` (COLMAP's criteria, consistency, a bounded region), ``c.beyond_thresholds`` and ``c.score``
    (the ranking by proven extents) under the thresholds ``th``."""
    why = []
    status = CertificateStatus.of(c.status)
    if c.num_inliers < th["min_inliers"]:
        why.append(f"too few inliers ({c.num_inliers} < {th['min_inliers']:g})")
    if status is CertificateStatus.INCONSISTENT:
        why.append("inconsistent: no calibrated pose fits its inliers within τ")
    if c.cam2_from_cam1 is None:
        why.append(f"no certified pose ({c.status or 'not certified'})")
    else:
        if th["require_optimal"] and status not in (CertificateStatus.OPTIMAL, CertificateStatus.AMBIGUOUS):
            why.append(f"gap not reached ({c.status})")
        ub = c.upper_bound_px
        if ub is not None and ub > th["max_upper_bound_px"]:
            why.append(f"upper bound {ub:.2f} px > {th['max_upper_bound_px']:g} px")
        if c.forward_motion is not None and c.forward_motion > th["max_forward_motion"]:
            why.append(f"forward motion |t_z| = {c.forward_motion:.3f} > {th['max_forward_motion']:g}")
        if c.tri_angle_deg is None or c.tri_angle_deg < th["min_tri_angle_deg"]:
            why.append(f"median triangulation angle {c.tri_angle_deg or 0.0:.2f} deg < "
                       f"{th['min_tri_angle_deg']:g} deg")
        if not c.region_bounded and status is not CertificateStatus.INCONSISTENT:
            # never a number for an extent that was not bounded
            why.append(f"no bounded certified region ({c.status}: rotation "
                       f"{fmt_extent(c.rotation_extent_deg, '.3f', unit=' deg')}, baseline direction "
                       f"{fmt_extent(c.translation_extent_deg, unit=' deg')})")
    c.rejected = "; ".join(why) if why else None
    c.score = c.beyond_thresholds = None
    if not c.region_bounded or status is CertificateStatus.INCONSISTENT:
        return
    rot, tr = float(c.rotation_extent_deg), float(c.translation_extent_deg)  # type: ignore[arg-type]
    rot_th, tr_th = th["max_rotation_extent_deg"], th["max_translation_extent_deg"]
    # Ranked by the proven extents of the certified region: the pair whose pose the inliers pin down tightest (both
    # extents relative to their thresholds) seeds the map.
    c.score = 100.0 / (rot / rot_th + tr / tr_th + 1e-3)
    over = []
    if rot > rot_th:
        over.append(f"rotation {rot:.3f} deg > {rot_th:g} deg")
    if tr > tr_th:
        over.append(f"baseline direction {tr:.2f} deg > {tr_th:g} deg")
    if not over and c.is_ambiguous:
        over.append(f"{c.status}: a witness pose far from the certified one fits as well")
    c.beyond_thresholds = ", ".join(over) if over else None


def _rank_key(c: CandidatePair) -> Tuple[bool, float, int]:
    """Within the thresholds first, then by score (tightest region first), then by pair id."""
    return (c.beyond_thresholds is not None, -(c.score if c.score is not None else -1.0), c.pair_id)


def _no_pair_summary(cands: List[CandidatePair]) -> str:
    """Why no candidate passes, in one clause: of the candidates, how many are INCONSISTENT, how many others have no
    bounded certified region, how many with one fail COLMAP's criteria (disjoint counts)."""
    inconsistent = [c for c in cands if CertificateStatus.of(c.status) is CertificateStatus.INCONSISTENT]
    unbounded = [c for c in cands
                 if CertificateStatus.of(c.status) is not CertificateStatus.INCONSISTENT and not c.region_bounded]
    failing = len(cands) - len(inconsistent) - len(unbounded)
    parts = []
    if inconsistent:
        parts.append(f"{len(inconsistent)} INCONSISTENT")
    if unbounded:
        parts.append(f"{len(unbounded)} without a bounded certified region")
    if failing:
        parts.append(f"{failing} with a bounded region that fail{'s' if failing == 1 else ''} COLMAP's criteria")
    return f"of {len(cands)} candidate(s): " + ", ".join(parts) if parts else "no candidate"


def choose_initial_pair(database_path: str, *, min_inliers: int = 100, min_tri_angle_deg: float = 16.0,
                        max_forward_motion: float = 0.95, max_upper_bound_px: float = 4.0,
                        max_rotation_extent_deg: float = ENGINE_DEFAULTS.max_rotation_extent_deg,
                        max_translation_extent_deg: float = ENGINE_DEFAULTS.max_translation_extent_deg,
                        certify_missing: bool = True,
                        use_stored: bool = True, candidates: Optional[int] = 10,
                        pairs: Optional[Sequence[PairSpec]] = None,
                        settings: Optional[CertifySettings] = None, workers: int = 2,
                        relax: bool = True, require_optimal: bool = False) -> InitialPairChoice:
    """Choose the initial pair of an incremental reconstruction by the proven extents of certified regions.

    Every candidate gets a certificate with a certified pose region (stored, or certified now in memory) and is
    judged by COLMAP's criteria (inliers, triangulation angle, forward motion, certified UB ≤
    ``max_upper_bound_px``) and consistency (INCONSISTENT pairs are rejected). Those that pass and whose region is
    bounded (both proven extents below 180°) are ranked by their proven extents, tightest first: the candidates
    within both extent thresholds, then those beyond one (AMBIGUOUS pairs included: a witness lies beyond a
    threshold). The first one is chosen; when it is beyond a threshold, the reason and the log (a warning) say so,
    with its extents. Only when no candidate has a bounded region that passes does it raise
    :class:`NoInitialPairError` (``reconstruct`` then falls back to COLMAP's own initialisation).

    Args:
        database_path: COLMAP database (read only; nothing is written).
        min_inliers: minimum verified inlier matches (COLMAP's ``init_min_num_inliers``).
        min_tri_angle_deg: minimum median triangulation angle in degrees (``init_min_tri_angle``).
        max_forward_motion: maximum ``|t_z|`` of the unit translation (``init_max_forward_motion``).
        max_upper_bound_px: maximum certified L∞ error in pixels (COLMAP's 4 px ``init_max_error``).
        max_rotation_extent_deg: rotation-extent threshold of the certified pose region, degrees.
        max_translation_extent_deg: baseline-direction-extent threshold of the certified region, degrees. Both
            thresholds rank (within both before beyond one) and are the engine's ambiguity thresholds of the
            candidates certified in memory; they never reject a candidate whose region is bounded.
        certify_missing: certify (in memory) candidates without a usable stored certificate, and those whose stored
            certificate has no bounded region (e.g. ``certinit certify`` stopped an AMBIGUOUS pair at its witness),
            unless it is INCONSISTENT.
        use_stored: use certificates stored by ``certinit certify`` (and still current).
        candidates: consider only the N verified pairs with the most inliers (None: all).
        pairs: restrict the candidates to these pairs (image names or ids).
        settings: engine settings for on-demand certification (default :data:`CHOOSER_SETTINGS`: to the gap past a
            witness, with the extent stage); their region thresholds are replaced by the two above. Settings that
            stop at a witness (``stop_if_ambiguous``) leave an AMBIGUOUS candidate's region not bounded, and without
            the extent stage narrow-field regions stay unbounded too (kermit's, docs/benchmarks.md): fewer
            candidates to rank.
        workers: pairs certified at the same time (engine single-threaded per pair).
        require_optimal: reject pairs whose certification stopped before a decision (time/cube/resolution
            limit). By default they stay candidates if their region is bounded: their pose, upper bound and
            proven extents are valid.
        relax: if no pair passes, halve ``min_inliers`` then ``min_tri_angle_deg`` (as COLMAP's incremental
            pipeline does), at most twice each.

    Returns:
        An :class:`InitialPairChoice`. Raises :class:`NoInitialPairError` if no candidate passes.
    """
    t0 = time.perf_counter()
    settings = dataclasses.replace(settings or CHOOSER_SETTINGS, max_rotation_extent_deg=float(max_rotation_extent_deg),
                                   max_translation_extent_deg=float(max_translation_extent_deg))
    database_path = os.fspath(database_path)
    check_database(database_path, for_writing=False)
    project = read_project(database_path, check=False)
    dbw.use_colmaps_own_poses(project, database_path)
    if pairs is not None:
        wanted = []
        for a, b in pairs:
            i1, i2 = resolve_image(project, a, where="pair"), resolve_image(project, b, where="pair")
            wanted.append(pair_id_from_image_ids(i1, i2))
        pool_ids = [p for p in sorted(set(wanted)) if p in project.geometries]
        if not pool_ids:
            raise NoInitialPairError(f"{database_path}: the requested pair(s) have no two-view geometry",
                                     "the requested pair has no two-view geometry")
    else:
        pool_ids = [p for p, r in project.geometries.items()
                    if r.config in CERTIFIABLE_CONFIGS and r.num_inliers >= min(15, min_inliers)]
    pool_ids.sort(key=lambda p: (-project.geometries[p].num_inliers, p))
    n_all = len(project.geometries)
    if candidates is not None and pairs is None:
        pool_ids = pool_ids[:max(1, int(candidates))]
    stored = dbw.current_certificates(database_path) if use_stored else {}
    cache = BearingCache(project, tol_px=settings.tol_px)
    cands: List[CandidatePair] = []
    todo: List[Tuple[CandidatePair, PairCorrespondences]] = []
    again = 0
    for pid in pool_ids:
        rec = project.geometries[pid]
        pc = pair_correspondences(project, pid, cache, source="inliers")
        c = CandidatePair(pair_id=pid, image_id1=pc.image_id1, image_id2=pc.image_id2, name1=pc.name1,
                          name2=pc.name2, num_inliers=rec.num_inliers, num_used=pc.num_used,
                          focal_px=pair_focal_px(project, pc.image_id1, pc.image_id2))
        cands.append(c)
        if pc.error is not None:
            c.status = SKIPPED_STATUS
            continue
        s = stored.get(pid)
        recertify = certify_missing and pc.num_used >= 5
        if s is not None and (not recertify or _stored_region_bounded(s)
                              or CertificateStatus.of(s["status"]) is CertificateStatus.INCONSISTENT):
            _fill_from_stored(c, pc, s)
            continue
        if recertify:
            if s is not None:
                c.stored_status = str(s["status"])
                again += 1
            todo.append((c, pc))
    if todo:
        logger.info("certifying %d candidate pair(s) for the initial pair (in memory%s)", len(todo),
                    f"; {again} of them stored without a bounded region" if again else "")

        def run(item):
            c, pc = item
            ts = time.perf_counter()
            try:
                cert = _certify_in_memory(pc, settings, c.focal_px, 1 if workers > 1 else None)
            except Exception as e:  # per-pair failure: the candidate is rejected with the reason
                c.status = FAILED_STATUS
                logger.warning("pair %s %s: certification failed: %s", c.name1, c.name2, e)
                return
            c.seconds = time.perf_counter() - ts
            _fill_from_certificate(c, pc, cert)

        with ThreadPoolExecutor(max_workers=max(1, int(workers)), thread_name_prefix="certinit-init") as ex:
            list(ex.map(run, todo))
    th = dict(min_inliers=float(min_inliers), min_tri_angle_deg=float(min_tri_angle_deg),
              max_forward_motion=float(max_forward_motion), max_upper_bound_px=float(max_upper_bound_px),
              max_rotation_extent_deg=float(max_rotation_extent_deg),
              max_translation_extent_deg=float(max_translation_extent_deg),
              require_optimal=float(bool(require_optimal)))
    relaxations = 0
    schedule = ["min_inliers", "min_tri_angle_deg"] * 2 if relax and pairs is None else []
    while True:
        for c in cands:
            _judge(c, th)
        ok = [c for c in cands if c.rejected is None]
        if ok or not schedule:
            break
        key = schedule.pop(0)
        th[key] = th[key] / 2.0
        relaxations += 1
        logger.info("no candidate passes; relaxing %s to %g (as COLMAP does)", key, th[key])
    ok.sort(key=_rank_key)
    rej = sorted((c for c in cands if c.rejected is not None), key=_rank_key)
    ranking = ok + rej
    for c in ranking:
        logger.debug("initial-pair candidate %s", c.line())
    requested = False
    limits = (f"the {th['max_rotation_extent_deg']:g} deg / {th['max_translation_extent_deg']:g} deg "
              "thresholds (rotation / baseline direction)")
    if not ok:
        if pairs is not None and cands and cands[0].cam2_from_cam1 is not None:
            best = cands[0]  # an explicitly requested pair is used even if it fails a criterion
            requested = True
            reason = f"requested pair (fails: {best.rejected}), certified region {best.extents_text()}"
            logger.warning("initial pair %s %s was requested but %s", best.name1, best.name2, best.rejected)
        else:
            detail = "; ".join(f"{c.name1} {c.name2}: {c.rejected}" for c in ranking[:3])
            summary = _no_pair_summary(cands)
            raise NoInitialPairError(f"{database_path}: no initial pair among {len(cands)} candidate(s) passes the "
                                     f"criteria with a bounded certified region ({summary}; {detail})", summary)
    else:
        best = ok[0]
        nxt = ok[1] if len(ok) > 1 else None
        within = [c for c in ok if c.beyond_thresholds is None]
        facts = (f"certified region {best.extents_text()} (rotation / baseline direction), score {best.score:.1f}, "
                 f"{best.num_used} correspondences, certified UB {best.upper_bound_px:.2f} px ({best.status}), "
                 f"median triangulation angle {best.tri_angle_deg:.1f} deg, |t_z| {best.forward_motion:.2f}")
        if within:
            reason = (f"tightest certified region of {len(within)} candidate(s) within {limits} ({len(ok)} pass "
                      f"COLMAP's criteria, {len(rej)} rejected): {facts}")
        else:
            reason = (f"no candidate's certified region is within {limits}; the tightest of {len(ok)} candidate(s) "
                      f"that pass COLMAP's criteria ({len(rej)} rejected) is beyond them "
                      f"({best.beyond_thresholds}): {facts}")
        if nxt is not None:
            reason += f"; next {nxt.name1} {nxt.name2}: region {nxt.extents_text()}, score {nxt.score:.1f}"
    choice = InitialPairChoice(pair=best, reason=reason, ranking=ranking, thresholds=th,
                               relaxations=relaxations, not_considered=n_all - len(cands),
                               seconds=time.perf_counter() - t0, requested=requested)
    if requested or choice.within_thresholds:
        logger.info("initial pair %s %s: %s", best.name1, best.name2, reason)
    else:
        logger.warning("initial pair %s %s: %s", best.name1, best.name2, reason)
    return choice
