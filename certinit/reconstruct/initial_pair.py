"""The certified initial pair of an incremental reconstruction: candidate pairs of a COLMAP database ranked by
their certificates (:func:`choose_initial_pair`), the best one returned with its certified pose and the reason, plus
every rejected candidate and why. Frames and units: :mod:`certinit.reconstruct`.
"""

from __future__ import annotations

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
from ..runner.pair import CertifySettings, certify_correspondences, pair_focal_px, refine_pair
from ..rotations import matrix_from_quat_wxyz

logger = logging.getLogger("certinit")

#: Settings for on-demand certification of candidates (looser gap than ``certinit certify``: the choice
#: only needs the pose, the upper bound and the rotation region, not a 1 % gap).
CHOOSER_SETTINGS = CertifySettings(gap_tol=0.05, time_limit_s=30.0)


class NoInitialPairError(ProjectError):
    """No candidate pair passes the initial-pair criteria, even after COLMAP-style relaxation."""

    exit_code = 1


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
    source: str = "none"  #: "database" (stored certificate), "certified" (in memory now) or "none"
    status: Optional[str] = None  #: OPTIMAL | AMBIGUOUS | INCONSISTENT | TIME_LIMIT | ... | FAILED | SKIPPED
    upper_bound_rad: Optional[float] = None
    lower_bound_rad: Optional[float] = None
    focal_px: Optional[float] = None
    cam2_from_cam1: Any = None  #: pycolmap.Rigid3d, unit translation, stored order: the refined pose where there is one
    forward_motion: Optional[float] = None  #: |t_z| of the unit translation
    tri_angle_deg: Optional[float] = None  #: median triangulation angle, degrees
    rotation_extent_deg: Optional[float] = None  #: certified region (docs/method.md §8); None: not computed
    translation_extent_deg: Optional[float] = None  #: certified region, baseline direction; None: not computed
    ambiguous: bool = False  #: a witness pose far from the certified one fits as well
    rotation_volume: Optional[float] = None  #: rad³
    score: Optional[float] = None
    rejected: Optional[str] = None  #: None: passes every criterion; else the reasons
    certificate: Any = None  #: RelativePoseCertificate when certified in memory
    seconds: float = 0.0


    def line(self) -> str:
        def f(x, fmt):
            return "-" if x is None else format(x, fmt)
        verdict = "ok" if self.rejected is None else f"rejected: {self.rejected}"
        return (f"{self.name1} {self.name2}: {self.num_used}/{self.num_inliers} corr, "
                f"UB {f(self.upper_bound_px, '.3f')} px,"
                f" rot extent {fmt_extent(self.rotation_extent_deg, '.3f', unit=' deg', missing='-')},"
                f" tri {f(self.tri_angle_deg, '.1f')} deg,"
                f" |tz| {f(self.forward_motion, '.2f')}, score {f(self.score, '.1f')} ({verdict})")


@dataclass
class InitialPairChoice:
    """The chosen initial pair (stored order) with its certificate values and the full ranking."""

    pair: CandidatePair
    reason: str
    ranking: List[CandidatePair]  #: every candidate considered: passing ones by score first, then rejected
    thresholds: Dict[str, float]  #: criteria finally applied (after any relaxation)
    relaxations: int  #: how many times the thresholds were relaxed (COLMAP-style halving)
    not_considered: int  #: pairs left out by the ``candidates`` limit or by the config/inlier pre-filter
    seconds: float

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
    # refined only where the pose can seed the map (an OPTIMAL candidate): the refinement costs up to a few tenths
    # of a second a pair, and AMBIGUOUS or INCONSISTENT candidates are rejected anyway
    cert = certify_correspondences(pc, settings, focal_px=focal_px, threads=threads, refine=False)
    if settings.refine and cert.status is CertificateStatus.OPTIMAL:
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


def _judge(c: CandidatePair, th: Dict[str, float]) -> None:
    why = []
    status = CertificateStatus.of(c.status)
    if c.num_inliers < th["min_inliers"]:
        why.append(f"too few inliers ({c.num_inliers} < {th['min_inliers']:g})")
    if status in (CertificateStatus.AMBIGUOUS, CertificateStatus.INCONSISTENT) or c.ambiguous:
        why.append("inconsistent: no calibrated pose fits its inliers within τ"
                   if status is CertificateStatus.INCONSISTENT
                   else "ambiguous: a pose far from the certified one fits as well")
    if c.cam2_from_cam1 is None:
        why.append(f"no certified pose ({c.status or 'not certified'})")
    else:
        if status is not CertificateStatus.OPTIMAL and th["require_optimal"]:
            why.append(f"gap not reached ({c.status})")
        ub = c.upper_bound_px
        if ub is not None and ub > th["max_upper_bound_px"]:
            why.append(f"upper bound {ub:.2f} px > {th['max_upper_bound_px']:g} px")
        if c.forward_motion is not None and c.forward_motion > th["max_forward_motion"]:
            why.append(f"forward motion |t_z| = {c.forward_motion:.3f} > {th['max_forward_motion']:g}")
        if c.tri_angle_deg is None or c.tri_angle_deg < th["min_tri_angle_deg"]:
            why.append(f"median triangulation angle {c.tri_angle_deg or 0.0:.2f} deg < "
                       f"{th['min_tri_angle_deg']:g} deg")
        rot_big = c.rotation_extent_deg is not None and c.rotation_extent_deg > th["max_rotation_extent_deg"]
        tr_big = (c.translation_extent_deg is not None
                  and c.translation_extent_deg > th["max_translation_extent_deg"])
        if (rot_big or tr_big) and not (extent_bounded(c.rotation_extent_deg)
                                        or extent_bounded(c.translation_extent_deg)):
            # never a number for a region that was not bounded (the search stopped at a witness)
            why.append("certified region not bounded (the search stopped at a witness)" if c.ambiguous
                       else "certified region not bounded")
        else:
            if rot_big:
                why.append(f"rotation not pinned down (certified region extends "
                           f"{fmt_extent(c.rotation_extent_deg, '.3f', unit=' deg')} > "
                           f"{th['max_rotation_extent_deg']:g} deg)")
            if tr_big:
                why.append(f"baseline direction not pinned down (certified region extends "
                           f"{fmt_extent(c.translation_extent_deg, unit=' deg')} > "
                           f"{th['max_translation_extent_deg']:g} deg)")
    c.rejected = "; ".join(why) if why else None
    c.score = None
    if c.cam2_from_cam1 is not None and c.tri_angle_deg is not None:
        if c.rotation_extent_deg is not None and c.translation_extent_deg is not None:
            # Ranked by the certified region: the pair whose pose the inliers pin down tightest (both extents
            # relative to their thresholds) seeds the map.
            c.score = 100.0 / (c.rotation_extent_deg / th["max_rotation_extent_deg"]
                               + c.translation_extent_deg / th["max_translation_extent_deg"] + 1e-3)
        else:
            # A stored certificate of an earlier certinit without a region: the old heuristic, scaled below
            # any certified region's score.
            ub = c.upper_bound_px or 0.0
            c.score = 1e-3 * (c.num_used * math.sin(math.radians(min(c.tri_angle_deg, 90.0))) / (1.0 + ub))


def choose_initial_pair(database_path: str, *, min_inliers: int = 100, min_tri_angle_deg: float = 16.0,
                        max_forward_motion: float = 0.95, max_upper_bound_px: float = 4.0,
                        max_rotation_extent_deg: float = 2.0, max_translation_extent_deg: float = 10.0,
                        certify_missing: bool = True,
                        use_stored: bool = True, candidates: Optional[int] = 10,
                        pairs: Optional[Sequence[PairSpec]] = None,
                        settings: Optional[CertifySettings] = None, workers: int = 2,
                        relax: bool = True, require_optimal: bool = False) -> InitialPairChoice:
    """Choose the initial pair of an incremental reconstruction from certificates.

    Args:
        database_path: COLMAP database (read only; nothing is written).
        min_inliers: minimum verified inlier matches (COLMAP's ``init_min_num_inliers``).
        min_tri_angle_deg: minimum median triangulation angle in degrees (``init_min_tri_angle``).
        max_forward_motion: maximum ``|t_z|`` of the unit translation (``init_max_forward_motion``).
        max_upper_bound_px: maximum certified L∞ error in pixels (COLMAP's 4 px ``init_max_error``).
        max_rotation_extent_deg: maximum rotation extent of the certified pose region, degrees.
        max_translation_extent_deg: maximum baseline-direction extent of the certified region, degrees.
            AMBIGUOUS and INCONSISTENT pairs are never chosen; passing pairs are ranked by their extents.
        certify_missing: certify (in memory) candidates without a usable stored certificate.
        use_stored: use certificates stored by ``certinit certify`` (their survivor region is not stored, so
            the rotation-region criterion is not applied to them).
        candidates: consider only the N verified pairs with the most inliers (None: all).
        pairs: restrict the candidates to these pairs (image names or ids).
        settings: engine settings for on-demand certification (default :data:`CHOOSER_SETTINGS`).
        workers: pairs certified at the same time (engine single-threaded per pair).
        require_optimal: reject pairs whose certification stopped before the gap (time/cube/resolution
            limit). By default they stay candidates: their pose and upper bound are valid, and their
            surviving rotation region, which such certificates keep, is checked against
            ``max_rotation_extent_deg``.
        relax: if no pair passes, halve ``min_inliers`` then ``min_tri_angle_deg`` (as COLMAP's incremental
            pipeline does), at most twice each.

    Returns:
        An :class:`InitialPairChoice`. Raises :class:`NoInitialPairError` if nothing passes.
    """
    t0 = time.perf_counter()
    settings = settings or CHOOSER_SETTINGS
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
            raise NoInitialPairError(f"{database_path}: the requested pair(s) have no two-view geometry")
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
        if s is not None:
            c.source, c.status = "database", s["status"]
            c.upper_bound_rad, c.lower_bound_rad = s["upper_bound_rad"], s["lower_bound_rad"]
            c.rotation_extent_deg = s.get("rotation_extent_deg")
            c.translation_extent_deg = s.get("translation_extent_deg")
            c.ambiguous = bool(s.get("ambiguous"))
            # the refined pose (the most accurate one the certificate vouches for) where the row has one
            q, t = ("rq", "rt") if s.get("rqw") is not None else ("q", "t")
            R = matrix_from_quat_wxyz([s[q + k] for k in "wxyz"])
            _fill_geometry(c, pc, R, np.array([s[t + k] for k in "xyz"], float))
            continue
        if certify_missing and pc.num_used >= 5:
            todo.append((c, pc))
    if todo:
        logger.info("certifying %d candidate pair(s) for the initial pair (in memory)", len(todo))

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
            c.source, c.status, c.certificate = "certified", cert.status.name, cert
            c.upper_bound_rad, c.lower_bound_rad = float(cert.upper_bound_rad), float(cert.lower_bound_rad)
            if cert.refined is not None:  # the most accurate pose the certificate vouches for
                _fill_geometry(c, pc, cert.refined.rotation, np.asarray(cert.refined.translation, float))
            else:
                _fill_geometry(c, pc, cert.rotation, np.asarray(cert.translation, float))
            ext, vol = certificate_rotation_region(cert)
            c.rotation_volume = vol
            c.ambiguous = bool(cert.ambiguous)
            if math.isfinite(cert.rotation_extent_deg):
                c.rotation_extent_deg = float(cert.rotation_extent_deg)
                c.translation_extent_deg = float(cert.translation_extent_deg)
            else:
                c.rotation_extent_deg = math.degrees(ext)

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
    ok.sort(key=lambda c: (-(c.score or 0.0), c.pair_id))
    rej = sorted((c for c in cands if c.rejected is not None),
                 key=lambda c: (-(c.score if c.score is not None else -1.0), c.pair_id))
    ranking = ok + rej
    for c in ranking:
        logger.debug("initial-pair candidate %s", c.line())
    if not ok:
        if pairs is not None and cands and cands[0].cam2_from_cam1 is not None:
            best = cands[0]  # an explicitly requested pair is used even if it fails a criterion
            reason = f"requested pair (fails: {best.rejected})"
            logger.warning("initial pair %s %s was requested but %s", best.name1, best.name2, best.rejected)
        else:
            detail = "; ".join(f"{c.name1} {c.name2}: {c.rejected}" for c in ranking[:3])
            raise NoInitialPairError(f"{database_path}: no initial pair among {len(cands)} candidate(s) "
                                     f"passes the criteria ({detail})")
    else:
        best = ok[0]
        nxt = ok[1] if len(ok) > 1 else None
        reason = (f"best score {best.score:.1f} of {len(ok)} passing candidate(s) ({len(rej)} rejected): "
                  f"{best.num_used} correspondences, certified UB {best.upper_bound_px:.2f} px "
                  f"({best.status}), median triangulation angle {best.tri_angle_deg:.1f} deg, "
                  f"|t_z| {best.forward_motion:.2f}, certified region "
                  + ("not stored" if best.rotation_extent_deg is None else
                     f"{fmt_extent(best.rotation_extent_deg, unit=' deg')} / "
                     + fmt_extent(best.translation_extent_deg, '.1f', unit=' deg', missing='?'))
                  + (f"; next best {nxt.name1} {nxt.name2} scores {nxt.score:.1f}" if nxt else ""))
    choice = InitialPairChoice(pair=best, reason=reason, ranking=ranking, thresholds=th,
                               relaxations=relaxations, not_considered=n_all - len(cands),
                               seconds=time.perf_counter() - t0)
    logger.info("initial pair %s %s: %s", best.name1, best.name2, reason)
    return choice
