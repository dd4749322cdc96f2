"""Reconstruction hook: a certified initial pair for incremental mapping, certified poses for global mapping.

Two entry points:

* :func:`choose_initial_pair` ranks candidate pairs of a COLMAP database by their certificates and returns
  the best one with its certified pose and the reason, plus every rejected candidate and why.
* :func:`reconstruct` runs pycolmap's incremental mapping seeded with that pair and pose (everything after
  the seed is COLMAP's own pipeline), or pycolmap's global mapping (GLOMAP) on a database whose two-view
  geometries hold certified poses.

Frames and units
----------------
* A pair is handled in COLMAP's stored order ``image_id1 < image_id2``; ``cam2_from_cam1`` maps points of
  camera 1's frame into camera 2's frame (``x2 = R x1 + t``), with a unit translation (the scale of a
  two-view pose is arbitrary).
* Angles of the certificate are in radians (``*_rad``); derived diagnostics for people are in degrees
  (``*_deg``); pixel values use the mean focal length of the two cameras (``tan(angle) * f``).
* ``forward_motion`` is ``|t_z|`` of the unit translation, the quantity COLMAP compares with
  ``init_max_forward_motion``.
* The triangulation angle of a correspondence is the angle at the midpoint-triangulated 3-D point between
  the two viewing rays; points at infinity or behind a camera count as 0 (conservative). Its median over
  the certified correspondences is compared with ``init_min_tri_angle``.
* ``rotation_extent_deg`` bounds how far any rotation not excluded by the search (the certificate's
  surviving cubes, angle-axis centres and half-sides in radians) lies from the certified rotation:
  ``max over cubes of angle(R(centre), R*) + sqrt(3) * half_side`` (the angle-axis map is 1-Lipschitz in
  the rotation angle, Hartley & Kahl 2009). ``rotation_volume`` is the survivors' total angle-axis volume
  (rad³). A certificate that reached its gap has no survivors; its region is then measured at the
  deepest search phase that still had live cubes (see :func:`certificate_rotation_region`).
  Certificates stored in the database do not keep the region, so the criterion is skipped for them.

Logging goes to the ``certinit`` logger only; nothing here configures handlers.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .bounds_view import BoundsInPixels
from . import database_writer as dbw
from .colmap_io import (CERTIFIABLE_CONFIGS, BearingCache, PairCorrespondences, ProjectError,
                        check_database, image_ids_from_pair_id, pair_correspondences, pair_id_from_image_ids,
                        read_project)
from .pairs import PairSpec, resolve_image, select_pairs
from .project import CertifySettings, certify_correspondences, certify_project, pair_focal_px

logger = logging.getLogger("certinit")

#: Files of a binary COLMAP model.
MODEL_FILES = ("cameras.bin", "images.bin", "points3D.bin", "rigs.bin", "frames.bin")

#: Settings for on-demand certification of candidates (looser gap than ``certinit certify``: the choice
#: only needs the pose, the upper bound and the rotation region, not a 1 % gap).
CHOOSER_SETTINGS = CertifySettings(gap_tol=0.05, time_limit_s=30.0)


class NoInitialPairError(ProjectError):
    """No candidate pair passes the initial-pair criteria, even after COLMAP-style relaxation."""

    exit_code = 1


class ReconstructionError(ProjectError):
    """Seeding or mapping failed (e.g. the seed has no triangulated points)."""

    exit_code = 1


class ReconstructInputError(ProjectError, ValueError):
    """A bad argument of :func:`reconstruct` (unknown mode, missing image directory, ...)."""

    exit_code = 2


# --------------------------------------------------------------------------------------
# geometry of a candidate
# --------------------------------------------------------------------------------------
def _rotation_angle(R: np.ndarray) -> np.ndarray:
    """Rotation angle(s) in radians of (..., 3, 3) matrices."""
    tr = np.trace(R, axis1=-2, axis2=-1)
    return np.arccos(np.clip((tr - 1.0) * 0.5, -1.0, 1.0))


def triangulation_angles(R: np.ndarray, t: np.ndarray, rays1: np.ndarray, rays2: np.ndarray) -> np.ndarray:
    """Triangulation angle (radians) of every correspondence under the pose ``x2 = R x1 + t``.

    Midpoint triangulation in camera 1's frame (camera 2's centre is ``c = -Rᵀ t``); the angle is
    ``∠(X, X - c)``. Near-parallel rays (point at infinity) and points behind either camera give 0.
    """
    R = np.asarray(R, float)
    t = np.asarray(t, float)
    c = -R.T @ t
    u = np.asarray(rays1, float)
    v = np.asarray(rays2, float) @ R  # rows: Rᵀ r2, camera-2 rays in camera 1's frame
    b = np.einsum("ij,ij->i", u, v)
    d = -(u @ c)  # u · (0 - c)
    e = -(v @ c)  # v · (0 - c)
    den = 1.0 - b * b
    ok = den > 1e-12
    den_safe = np.where(ok, den, 1.0)
    s1 = (b * e - d) / den_safe  # depth along ray 1
    s2 = (e - b * d) / den_safe  # depth along ray 2 (from c)
    ok &= (s1 > 0) & (s2 > 0)
    X = 0.5 * (s1[:, None] * u + c[None, :] + s2[:, None] * v)
    Y = X - c[None, :]
    nx, ny = np.linalg.norm(X, axis=1), np.linalg.norm(Y, axis=1)
    ok &= (nx > 0) & (ny > 0)
    cosang = np.einsum("ij,ij->i", X, Y) / np.where(ok, nx * ny, 1.0)
    ang = np.arccos(np.clip(cosang, -1.0, 1.0))
    return np.where(ok, ang, 0.0)


def rotation_region(R: np.ndarray, centres: np.ndarray, half_sides: np.ndarray) -> Tuple[float, float]:
    """(extent in radians, total volume in rad³) of the surviving rotation cubes around ``R``.

    Extent = max over cubes of ∠(R(centre), R) + √3·half_side: no rotation of a surviving cube is farther
    than that from ``R``. Empty survivors give (0, 0)."""
    centres = np.asarray(centres, float).reshape(-1, 3)
    h = np.asarray(half_sides, float).reshape(-1)
    if centres.shape[0] == 0:
        return 0.0, 0.0
    from scipy.spatial.transform import Rotation
    Rc = Rotation.from_rotvec(centres).as_matrix()
    rel = np.einsum("nij,kj->nik", Rc, np.asarray(R, float))  # Rc Rᵀ
    ext = _rotation_angle(rel) + math.sqrt(3.0) * h
    return float(ext.max()), float(np.sum((2.0 * h) ** 3))


def certificate_rotation_region(cert) -> Tuple[float, float]:
    """(extent in radians, volume in rad³) of the rotation region a certificate did not exclude.

    With survivors (time/cube/resolution limit) this is :func:`rotation_region` of them. When the gap was
    reached the search ends with no survivors (every cube is proven to miss ``UB - gap``); the region is
    then measured at the deepest phase that still had live cubes: its live volume ``V`` and the extent
    ``(3V / 4π)^(1/3) + √3·h`` (equivalent-ball radius plus the half-diagonal of that phase's cubes)."""
    if len(cert.survivor_half_sides):
        return rotation_region(cert.rotation, cert.survivor_centres, cert.survivor_half_sides)
    live = [p for p in cert.stats.phases if p.survived > 0]
    if not live:
        return 0.0, 0.0
    p = live[-1]
    vol = p.survived * (2.0 * p.half_side_rad) ** 3
    return (3.0 * vol / (4.0 * math.pi)) ** (1.0 / 3.0) + math.sqrt(3.0) * p.half_side_rad, vol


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
    cam2_from_cam1: Any = None  #: pycolmap.Rigid3d, unit translation, stored order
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
                f" rot extent {f(self.rotation_extent_deg, '.3f')} deg, tri {f(self.tri_angle_deg, '.1f')} deg,"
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
# certificates of candidates
# --------------------------------------------------------------------------------------
def _stored_certificates(database: str) -> Dict[int, Dict[str, Any]]:
    """Stored certificates whose pose is still the database's current geometry (pair id -> row)."""
    certs, hashes = dbw.read_state(database)
    out = {}
    for pid, c in certs.items():
        if c.get("status") not in dbw.ENGINE_STATUSES or c.get("qw") is None:
            continue
        if c.get("geometry_written") and hashes.get(pid) != c.get("geometry_sha1"):
            continue  # COLMAP (or someone) rewrote the row since: the stored certificate is stale
        out[pid] = c
    return out


def _certify_in_memory(pc: PairCorrespondences, settings: CertifySettings, focal_px: float,
                       threads: Optional[int]):
    return certify_correspondences(pc, settings, focal_px=focal_px, threads=threads)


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
    if c.num_inliers < th["min_inliers"]:
        why.append(f"too few inliers ({c.num_inliers} < {th['min_inliers']:g})")
    if c.status in ("AMBIGUOUS", "INCONSISTENT") or c.ambiguous:
        why.append("ambiguous: a pose far from the certified one fits as well" if c.status != "INCONSISTENT"
                   else "inconsistent: no calibrated pose fits its inliers within τ")
    if c.cam2_from_cam1 is None:
        why.append(f"no certified pose ({c.status or 'not certified'})")
    else:
        if c.status != "OPTIMAL" and th["require_optimal"]:
            why.append(f"gap not reached ({c.status})")
        ub = c.upper_bound_px
        if ub is not None and ub > th["max_upper_bound_px"]:
            why.append(f"upper bound {ub:.2f} px > {th['max_upper_bound_px']:g} px")
        if c.forward_motion is not None and c.forward_motion > th["max_forward_motion"]:
            why.append(f"forward motion |t_z| = {c.forward_motion:.3f} > {th['max_forward_motion']:g}")
        if c.tri_angle_deg is None or c.tri_angle_deg < th["min_tri_angle_deg"]:
            why.append(f"median triangulation angle {c.tri_angle_deg or 0.0:.2f} deg < "
                       f"{th['min_tri_angle_deg']:g} deg")
        if c.rotation_extent_deg is not None and c.rotation_extent_deg > th["max_rotation_extent_deg"]:
            why.append(f"rotation not pinned down (certified region extends "
                       f"{c.rotation_extent_deg:.3f} deg > {th['max_rotation_extent_deg']:g} deg)")
        if (c.translation_extent_deg is not None
                and c.translation_extent_deg > th["max_translation_extent_deg"]):
            why.append(f"baseline direction not pinned down (certified region extends "
                       f"{c.translation_extent_deg:.2f} deg > {th['max_translation_extent_deg']:g} deg)")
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
    stored = _stored_certificates(database_path) if use_stored else {}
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
            c.status = "SKIPPED"
            continue
        s = stored.get(pid)
        if s is not None:
            c.source, c.status = "database", s["status"]
            c.upper_bound_rad, c.lower_bound_rad = s["upper_bound_rad"], s["lower_bound_rad"]
            c.rotation_extent_deg = s.get("rotation_extent_deg")
            c.translation_extent_deg = s.get("translation_extent_deg")
            c.ambiguous = bool(s.get("ambiguous"))
            R = dbw_rotation(s)
            _fill_geometry(c, pc, R, np.array([s["tx"], s["ty"], s["tz"]], float))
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
                c.status = "FAILED"
                logger.warning("pair %s %s: certification failed: %s", c.name1, c.name2, e)
                return
            c.seconds = time.perf_counter() - ts
            c.source, c.status, c.certificate = "certified", cert.status.name, cert
            c.upper_bound_rad, c.lower_bound_rad = float(cert.upper_bound_rad), float(cert.lower_bound_rad)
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
                     f"{best.rotation_extent_deg:.2f} deg / "
                     + ("?" if best.translation_extent_deg is None else f"{best.translation_extent_deg:.1f} deg"))
                  + (f"; next best {nxt.name1} {nxt.name2} scores {nxt.score:.1f}" if nxt else ""))
    choice = InitialPairChoice(pair=best, reason=reason, ranking=ranking, thresholds=th,
                               relaxations=relaxations, not_considered=n_all - len(cands),
                               seconds=time.perf_counter() - t0)
    logger.info("initial pair %s %s: %s", best.name1, best.name2, reason)
    return choice


def dbw_rotation(row: Dict[str, Any]) -> np.ndarray:
    """Rotation matrix of a stored certificate row (quaternion w, x, y, z)."""
    from scipy.spatial.transform import Rotation
    return Rotation.from_quat([row["qx"], row["qy"], row["qz"], row["qw"]]).as_matrix()


# --------------------------------------------------------------------------------------
# reconstruction
# --------------------------------------------------------------------------------------
@dataclass
class PoseSources:
    """Where the relative poses that global mapping starts from come from (counts of verified pairs)."""

    pairs: int  #: two-view geometries with at least ``min_num_matches`` inliers
    with_stored_pose: int  #: of these, pairs whose geometry stores cam2_from_cam1 (used as is)
    certified: int  #: of these, pairs whose stored pose is certinit's (certificate matches the row)
    without_pose: int  #: pairs global mapping decomposes itself (``decompose_relative_pose``)
    certified_pair_ids: List[int] = field(default_factory=list)


@dataclass
class ReconstructionResult:
    """Outcome of :func:`reconstruct`."""

    mapper: str  #: "incremental" | "global"
    init: str  #: "certified" | "colmap"
    reconstructions: Dict[int, Any]  #: pycolmap.Reconstruction by model index (as pycolmap returns them)
    num_images: int  #: images in the database
    choice: Optional[InitialPairChoice] = None  #: the certified initial pair (incremental + certified)
    seed_points3D: Optional[int] = None  #: points of the seed model before incremental mapping
    initial_pair_rotation_change_deg: Optional[float] = None  #: final model vs certificate, degrees
    initial_pair_translation_change_deg: Optional[float] = None  #: angle between unit translations, degrees
    pose_sources: Optional[PoseSources] = None  #: global mapping: where the relative poses came from
    database_used: str = ""  #: database actually mapped (a temporary copy for some global runs)
    timings: Dict[str, float] = field(default_factory=dict)  #: seconds per stage and "total"
    output_path: str = ""
    fallback_reason: Optional[str] = None  #: why COLMAP's own initialisation was used instead of a certified pair

    @property
    def best(self):
        """The model with the most registered images (None if there is none)."""
        if not self.reconstructions:
            return None
        return max(self.reconstructions.values(), key=lambda r: r.num_reg_images())

    @property
    def num_registered(self) -> int:
        b = self.best
        return 0 if b is None else int(b.num_reg_images())

    @property
    def registered_image_ids(self) -> List[int]:
        b = self.best
        return [] if b is None else sorted(int(i) for i in b.reg_image_ids())

    def __repr__(self) -> str:
        return f"ReconstructionResult({self.summary()})"

    def summary(self) -> str:
        parts = [f"{self.mapper} mapping ({self.init} init): {self.num_registered}/{self.num_images} images "
                 f"registered in {len(self.reconstructions)} model(s)"]
        b = self.best
        if b is not None:
            parts.append(f"{b.num_points3D()} points, mean reprojection error "
                         f"{b.compute_mean_reprojection_error():.3f} px")
        if self.choice is not None:
            c = self.choice.pair
            parts.append(f"initial pair {c.name1} {c.name2} (UB {c.upper_bound_px:.2f} px, {c.status})")
        if self.initial_pair_rotation_change_deg is not None:
            parts.append(f"its pose moved {self.initial_pair_rotation_change_deg:.3f} deg (rotation), "
                         f"{self.initial_pair_translation_change_deg:.3f} deg (translation) in BA")
        if self.pose_sources is not None:
            p = self.pose_sources
            parts.append(f"{p.with_stored_pose}/{p.pairs} pairs with a stored pose ({p.certified} certified), "
                         f"{p.without_pose} decomposed by COLMAP")
        parts.append(f"{self.timings.get('total', 0.0):.1f} s")
        return "; ".join(parts)


def relative_pose_in_model(rec, image_id1: int, image_id2: int):
    """cam2_from_cam1 of two registered images of a model (pycolmap.Rigid3d), or None."""
    try:
        i1, i2 = rec.images[image_id1], rec.images[image_id2]
    except (KeyError, IndexError):
        return None
    if not (i1.has_pose and i2.has_pose):
        return None
    return i2.cam_from_world() * i1.cam_from_world().inverse()


def pose_difference_deg(a, b) -> Tuple[float, float]:
    """(rotation angle between, angle between the translation directions) of two Rigid3d, degrees."""
    Ra, Rb = np.asarray(a.rotation.matrix()), np.asarray(b.rotation.matrix())
    rot = math.degrees(float(_rotation_angle(Ra @ Rb.T)))
    ta, tb = np.asarray(a.translation, float), np.asarray(b.translation, float)
    na, nb = np.linalg.norm(ta), np.linalg.norm(tb)
    if na < 1e-12 or nb < 1e-12:
        return rot, float("nan")
    tr = math.degrees(math.acos(max(-1.0, min(1.0, float(ta @ tb) / (na * nb)))))
    return rot, tr


def seed_reconstruction(database_path: str, options, image_id1: int, image_id2: int, cam2_from_cam1, *,
                        min_tri_angle_deg: Optional[float] = None):
    """Two-image seed model: register the pair with the given pose, triangulate, bundle-adjust, filter.

    ``cam2_from_cam1`` is in the given image order. Returns the pycolmap.Reconstruction (only the two
    registered images are kept)."""
    import pycolmap
    mopts = options.get_mapper()
    with pycolmap.Database.open(database_path) as db:
        cache = pycolmap.DatabaseCache.create(db, pycolmap.DatabaseCacheOptions(min_num_matches=15))
    rec = pycolmap.Reconstruction()
    mapper = pycolmap.IncrementalMapper(cache)
    mapper.begin_reconstruction(rec)
    # POSITIONAL ONLY: the binding's keyword names are wrong (pycolmap-4.2-notes §8)
    mapper.register_initial_image_pair(mopts, int(image_id1), int(image_id2), cam2_from_cam1)
    tri = options.get_triangulation()
    tri.min_angle = float(min_tri_angle_deg if min_tri_angle_deg is not None else mopts.init_min_tri_angle)
    for i in (image_id1, image_id2):
        mapper.triangulate_image(tri, int(i))
    mapper.adjust_global_bundle(mopts, options.get_global_bundle_adjustment())
    mapper.filter_points(mopts)
    mapper.end_reconstruction(False)
    return rec


def _global_pose_sources(database: str, min_num_matches: int) -> PoseSources:
    import pycolmap
    stored = _stored_certificates(database)
    n = with_pose = cert = 0
    cert_ids = []
    with pycolmap.Database.open(database) as db:
        ids, tvgs = db.read_two_view_geometries()
        for pid, g in zip(ids, tvgs):
            if len(g.inlier_matches) < min_num_matches:
                continue
            n += 1
            if g.cam2_from_cam1 is not None:
                with_pose += 1
                if int(pid) in stored:
                    cert += 1
                    cert_ids.append(int(pid))
    return PoseSources(pairs=n, with_stored_pose=with_pose, certified=cert, without_pose=n - with_pose,
                       certified_pair_ids=sorted(cert_ids))


def reconstruct(database_path: str, image_path: str, output_path: str, *, options: Any = None,
                init: str = "certified", mapper: str = "incremental",
                init_pair: Optional[Tuple[Any, Any]] = None, choose_options: Optional[Dict[str, Any]] = None,
                settings: Optional[CertifySettings] = None, certify_missing: bool = True,
                write_certificates: bool = False, strict: bool = False) -> ReconstructionResult:
    """Reconstruct a COLMAP database with pycolmap, starting from certified geometry.

    Args:
        database_path: COLMAP database. Incremental mapping reads it only; see ``write_certificates``.
        image_path: image directory (COLMAP requires it to exist; it may be empty when colours are not
            extracted).
        output_path: models are written to ``output_path/<index>`` by pycolmap.
        options: ``pycolmap.IncrementalPipelineOptions`` (incremental) or ``GlobalPipelineOptions``
            (global); default options if None. Not modified.
        init: "certified": incremental mapping starts from :func:`choose_initial_pair`'s pair and certified
            pose, seeded through ``pycolmap.IncrementalMapper``; global mapping runs on certified two-view
            geometries. "colmap": COLMAP's own initialisation / the database's own geometries.
        mapper: "incremental" or "global".
        init_pair: (name or id, name or id) to force the initial pair (both modes of ``init``).
        choose_options: extra keyword arguments for :func:`choose_initial_pair`; by default its thresholds
            are taken from ``options.mapper`` (init_min_num_inliers, init_min_tri_angle,
            init_max_forward_motion).
        settings: engine settings for on-demand certification.
        certify_missing: certify what is missing on demand (in memory for the initial pair; on a temporary
            copy of the database for global mapping, unless ``write_certificates``).
        write_certificates: global mapping: certify missing pairs into ``database_path`` itself
            (as ``certinit certify`` would) instead of a temporary copy.
        strict: incremental, init "certified": raise :class:`NoInitialPairError` when no pair passes. By
            default the reconstruction falls back to COLMAP's own initialisation (``fallback_reason`` says why):
            a user never gets less than plain COLMAP.

    Returns:
        A :class:`ReconstructionResult`.
    """
    import pycolmap

    if init not in ("certified", "colmap"):
        raise ReconstructInputError(f"init must be 'certified' or 'colmap', got {init!r}")
    if mapper not in ("incremental", "global"):
        raise ReconstructInputError(f"mapper must be 'incremental' or 'global', got {mapper!r}")
    database_path, image_path, output_path = map(os.fspath, (database_path, image_path, output_path))
    # COLMAP's mappers open the database read-write (pycolmap), so a read-only file is bad input here
    check_database(database_path, for_writing=True)
    if not os.path.isdir(image_path):
        raise ReconstructInputError(f"{image_path}: image directory does not exist")
    os.makedirs(output_path, exist_ok=True)
    t_all = time.perf_counter()
    project = read_project(database_path, check=False, with_keypoints=False)
    ids = None
    if init_pair is not None:
        ids = (resolve_image(project, init_pair[0], where="init pair"),
               resolve_image(project, init_pair[1], where="init pair"))
        if ids[0] == ids[1]:
            raise ReconstructInputError(f"init pair: {init_pair[0]!r} and {init_pair[1]!r} are the same image")
    res = ReconstructionResult(mapper=mapper, init=init, reconstructions={}, num_images=len(project.images),
                               database_used=database_path, output_path=output_path)
    if mapper == "incremental":
        opts = options if options is not None else pycolmap.IncrementalPipelineOptions()
        opts = pycolmap.IncrementalPipelineOptions(opts.todict()) if hasattr(opts, "todict") else opts
        choice = None
        if init == "certified":
            mo = opts.mapper
            kw: Dict[str, Any] = dict(
                min_inliers=int(mo.init_min_num_inliers), min_tri_angle_deg=float(mo.init_min_tri_angle),
                max_forward_motion=float(mo.init_max_forward_motion), certify_missing=certify_missing,
                settings=settings)
            kw.update(choose_options or {})
            if ids is not None:
                kw["pairs"] = [ids]
            t = time.perf_counter()
            try:
                choice = choose_initial_pair(database_path, **kw)
            except NoInitialPairError as e:
                if strict:
                    raise
                res.fallback_reason = str(e)
                logger.warning("no certified initial pair (%s); falling back to COLMAP's own initialisation "
                               "(--strict refuses instead)", e)
            res.timings["choose"] = time.perf_counter() - t
        if choice is None:
            if ids is not None:
                opts.init_image_id1, opts.init_image_id2 = ids
            t = time.perf_counter()
            res.reconstructions = dict(pycolmap.incremental_mapping(database_path, image_path, output_path, opts))
            res.timings["mapping"] = time.perf_counter() - t
        else:
            mo = opts.mapper
            res.choice = choice
            c = choice.pair
            t = time.perf_counter()
            min_tri = min(float(mo.init_min_tri_angle), choice.thresholds["min_tri_angle_deg"])
            seed = seed_reconstruction(database_path, opts, c.image_id1, c.image_id2, c.cam2_from_cam1,
                                       min_tri_angle_deg=min_tri)
            res.seed_points3D = int(seed.num_points3D())
            res.timings["seed"] = time.perf_counter() - t
            logger.info("seed model: %s %s with %d points", c.name1, c.name2, res.seed_points3D)
            if seed.num_reg_images() < 2 or seed.num_points3D() == 0:
                raise ReconstructionError(f"{database_path}: the certified seed {c.name1} {c.name2} has "
                                          f"{seed.num_points3D()} triangulated points after bundle adjustment")
            seed_dir = tempfile.mkdtemp(prefix="certinit-seed-")
            before = set(os.listdir(output_path))
            try:
                seed.write(seed_dir)
                t = time.perf_counter()
                res.reconstructions = dict(pycolmap.incremental_mapping(database_path, image_path, output_path,
                                                                        opts, input_path=seed_dir))
                res.timings["mapping"] = time.perf_counter() - t
            finally:
                shutil.rmtree(seed_dir, ignore_errors=True)
            # Continuing from input_path, pycolmap writes the model into output_path itself; put every model
            # in output_path/<index>, the layout of a fresh run.
            for name in MODEL_FILES:
                if name not in before and os.path.isfile(os.path.join(output_path, name)):
                    os.remove(os.path.join(output_path, name))
            for idx, r in res.reconstructions.items():
                d = os.path.join(output_path, str(idx))
                os.makedirs(d, exist_ok=True)
                r.write(d)
            final = None
            for r in sorted(res.reconstructions.values(), key=lambda r: -r.num_reg_images()):
                final = relative_pose_in_model(r, c.image_id1, c.image_id2)
                if final is not None:
                    break
            if final is not None:
                rot, tr = pose_difference_deg(final, c.cam2_from_cam1)
                res.initial_pair_rotation_change_deg, res.initial_pair_translation_change_deg = rot, tr
    else:
        gopts = options if options is not None else pycolmap.GlobalPipelineOptions()
        tmp = tempfile.mkdtemp(prefix="certinit-global-")
        try:
            db = database_path
            certified_before = _stored_certificates(database_path)
            if init == "colmap":
                if certified_before or dbw_tables_present(database_path):
                    db = os.path.join(tmp, "database.db")
                    shutil.copyfile(database_path, db)
                    n = dbw.restore(db)
                    logger.info("global mapping on a temporary copy with COLMAP's own geometries "
                                "(%d certinit geometr%s put back)", n, "y" if n == 1 else "ies")
            elif certify_missing:
                cs = settings or CertifySettings()
                missing = [pid for pid in select_pairs(project, min_inliers=cs.min_inliers).pair_ids
                           if pid not in certified_before]
                if missing:
                    if not write_certificates:
                        db = os.path.join(tmp, "database.db")
                        shutil.copyfile(database_path, db)
                    t = time.perf_counter()
                    pr = certify_project(db, settings=cs, workers=2, log_every_s=float("inf"),
                                         pairs=[image_ids_from_pair_id(pid) for pid in missing])
                    res.timings["certify"] = time.perf_counter() - t
                    logger.info("certified %d pair(s) without a certificate %s", len(pr.results),
                                "in place" if db == database_path else "on a temporary copy")
            res.database_used = db
            res.pose_sources = _global_pose_sources(db, int(getattr(gopts, "min_num_matches", 15)))
            p = res.pose_sources
            logger.info("global mapping: %d/%d pairs have a stored pose (%d certified by certinit); COLMAP "
                        "decomposes the %d without one", p.with_stored_pose, p.pairs, p.certified, p.without_pose)
            if init == "certified" and p.certified < p.pairs:
                logger.warning("%d of %d pairs are not certified; global mapping uses COLMAP's pose for them",
                               p.pairs - p.certified, p.pairs)
            t = time.perf_counter()
            res.reconstructions = dict(pycolmap.global_mapping(db, image_path, output_path, gopts))
            res.timings["mapping"] = time.perf_counter() - t
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        if res.database_used != database_path:
            res.database_used = "<temporary copy>"
    res.timings["total"] = time.perf_counter() - t_all
    logger.info("%s", res.summary())
    return res


def dbw_tables_present(database: str) -> bool:
    """True if the database has certinit's tables (a backup to restore)."""
    con = dbw.connect(database, readonly=True)
    try:
        return bool(con.execute("SELECT count(*) FROM sqlite_master WHERE type='table' AND name IN (?, ?)",
                                (dbw.CERT_TABLE, dbw.BACKUP_TABLE)).fetchone()[0])
    finally:
        con.close()
