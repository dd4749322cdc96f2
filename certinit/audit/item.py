"""One audited pair or image: its settings, its record (:class:`AuditItem`, the ``certinit_audit`` row) and the
work that fills it (:func:`audit_pair`, :func:`audit_image`: the model's error, the certificate, the verdicts).
Angles are radians, ``*_px`` = tan(angle)·focal_px, ``*_deg`` degrees."""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Any, Dict, Optional

import numpy as np

from ..bounds_view import BoundsInPixels
from ..camera_pose import certify_camera_pose
from ..certificate import FAILED_STATUS, SKIPPED_STATUS, CertificateStatus
from ..runner.pair import SearchSettings
from ..relative_pose import certify_relative_pose
from ..rotations import quat_wxyz_from_matrix
from .verdicts import (rotation_in_survivor_cube, rotation_difference_deg, camera_pose_errors,
                       camera_rotation_region_verdict, relative_pose_error, rotation_region_verdict)

logger = logging.getLogger("certinit")

PAIR, IMAGE = "pair", "image"
#: ratio thresholds of the summary buckets (model error / lower bound)
BUCKETS = (("within_1pct", 1.01), ("within_10pct", 1.10), ("within_2x", 2.0))
#: every bucket of :func:`bucket_of`, narrowest first
BUCKET_NAMES = ("within_1pct", "within_10pct", "within_2x", "above_2x", "not_audited")
#: statuses of an audited item: the certificate reached its gap (OPTIMAL, AMBIGUOUS) or a limit ended it (valid
#: bounds to compare the model with); from :class:`~certinit.certificate.CertificateStatus`
AUDITED_STATUSES = tuple(s.name for s in CertificateStatus
                         if s.gap_reached or s.is_limit or s is CertificateStatus.AMBIGUOUS)
MIN_CAMERA_POSE_OBSERVATIONS = 4


@dataclass(frozen=True)
class AuditSettings(SearchSettings):
    """Settings that change an audit's numbers (stored as JSON in every audit row). The search's ``gap_tol``,
    ``gap_abs`` (rad; also the floor of the ratio) and ``time_limit_s`` (per item) come first, from
    :class:`~certinit.runner.project.SearchSettings`."""

    min_inliers: int = 15  #: pairs: minimum verified inlier matches (and valid correspondences)
    region_tol: float = 0.1  #: the rotation region's level UB·(1 + region_tol) (not certify's τ)
    tol_px: float = 1e-2  #: keypoint round-trip tolerance of the bearings
    bound: str = "first"  #: camera pose: "first" or "zeroth" order bound


# --------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------
@dataclass
class AuditItem(BoundsInPixels):
    """One audited pair or image. Angles in radians, ``*_px`` = tan(angle)·focal_px, ``*_deg`` in degrees."""

    kind: str  #: "pair" or "image"
    item_id: int  #: pair id (stored order) or image id
    image_id1: int
    name1: str
    image_id2: Optional[int] = None  #: pairs only
    name2: Optional[str] = None
    status: str = FAILED_STATUS  #: OPTIMAL | AMBIGUOUS | TIME_LIMIT | CUBE_LIMIT | RESOLUTION_LIMIT | SKIPPED | FAILED
    reason: Optional[str] = None
    num_used: int = 0  #: correspondences (pairs) or 2D-3D observations (images) audited
    num_dropped: int = 0
    model_error_rad: Optional[float] = None  #: L∞ error of the model's pose on the same data
    lower_bound_rad: Optional[float] = None  #: certified: no pose does better
    upper_bound_rad: Optional[float] = None  #: achieved by the certificate's pose
    focal_px: Optional[float] = None
    rotation_best_rad: Optional[float] = None  #: best known error with the model's rotation
    region_threshold_rad: Optional[float] = None  #: the region level UB·(1 + region_tol) (not certify's τ)
    rotation_in_region: Optional[bool] = None  #: see the module docstring; None = undecided
    rotation_to_optimum_deg: Optional[float] = None  #: angle between the model's and the certified rotation
    translation_to_optimum_deg: Optional[float] = None  #: pairs: angle between the translation directions
    centre_to_optimum: Optional[float] = None  #: images: distance of the camera centres (model units)
    num_survivors: Optional[int] = None
    in_survivor_cube: Optional[bool] = None  #: None when the certificate has no survivors
    optimum_pose: Any = None  #: pycolmap.Rigid3d: cam2_from_cam1 (unit t) or cam_from_world
    model_pose: Any = None  #: pycolmap.Rigid3d: the model's cam2_from_cam1 (unit t) or cam_from_world
    cubes: Optional[int] = None
    seconds: float = 0.0
    #: pairs: the worst of the pair's used matches under the model's pose: its index (the pair's used matches, in
    #: order, as ``certinit explain`` numbers them), its two keypoint indices, its error, and the largest error of
    #: all the other matches (one mismatch that sets the model's error shows as a large gap between the two)
    worst_match_index: Optional[int] = None
    worst_keypoint1: Optional[int] = None
    worst_keypoint2: Optional[int] = None
    worst_error_rad: Optional[float] = None
    next_worst_error_rad: Optional[float] = None
    #: pairs: certify's verdict on the pair from ``certinit_certificates`` (a certificate still current for the
    #: pair's row), and the τ (``--max-error-px``) it was decided with; None when the pair has none
    certificate_status: Optional[str] = None
    certify_max_error_px: Optional[float] = None
    certificate: Any = None  #: the engine certificate (not stored; used by plots)
    rays: Any = None  #: (rays1, rays2) or (points3D, rays), kept only for plots

    @property
    def label(self) -> str:
        return self.name1 if self.kind == IMAGE else f"{self.name1} {self.name2}"

    @property
    def audited(self) -> bool:
        return self.status in AUDITED_STATUSES and self.model_error_rad is not None

    @property
    def excess_rad(self) -> Optional[float]:
        err, lb = self.model_error_rad, self.lower_bound_rad
        if not self.audited or err is None or lb is None:  # audited implies err is not None
            return None
        return err - lb

    @property
    def model_error_px(self) -> Optional[float]:
        return self.px(self.model_error_rad)

    @property
    def worst_error_px(self) -> Optional[float]:
        return self.px(self.worst_error_rad)

    @property
    def next_worst_error_px(self) -> Optional[float]:
        return self.px(self.next_worst_error_rad)

    @property
    def excess_px(self) -> Optional[float]:
        err_px, lb_px = self.px(self.model_error_rad), self.px(self.lower_bound_rad)
        if self.excess_rad is None or err_px is None or lb_px is None:  # both px set iff excess and focal are
            return None
        return err_px - lb_px

    ratio_floor_rad: float = 1e-6

    @property
    def ratio(self) -> Optional[float]:
        """model_error / LB with both floored at ``ratio_floor_rad`` (= gap_abs)."""
        err, lb = self.model_error_rad, self.lower_bound_rad
        if not self.audited or err is None or lb is None:  # audited implies err is not None
            return None
        a = self.ratio_floor_rad
        return max(err, a) / max(lb, a)

    def row(self, model_path: str, settings_key: str, version: str) -> Dict[str, Any]:
        """The ``certinit_audit`` row (also the CSV row)."""
        q = t = None
        if self.optimum_pose is not None:
            q = [float(v) for v in quat_wxyz_from_matrix(self.optimum_pose.rotation.matrix())]
            t = [float(v) for v in self.optimum_pose.translation]

        def b(v):
            return None if v is None else int(bool(v))

        return dict(
            kind=self.kind, item_id=self.item_id, image_id1=self.image_id1, image_id2=self.image_id2,
            image_name1=self.name1, image_name2=self.name2, model_path=model_path, status=self.status,
            reason=self.reason, num_used=self.num_used, num_dropped=self.num_dropped,
            model_error_rad=self.model_error_rad, lower_bound_rad=self.lower_bound_rad,
            upper_bound_rad=self.upper_bound_rad, gap_rad=self.gap_rad, excess_rad=self.excess_rad,
            ratio=self.ratio, focal_px=self.focal_px, model_error_px=self.model_error_px,
            lower_bound_px=self.lower_bound_px, upper_bound_px=self.upper_bound_px, excess_px=self.excess_px,
            rotation_best_rad=self.rotation_best_rad, region_threshold_rad=self.region_threshold_rad,
            rotation_in_region=b(self.rotation_in_region), rotation_to_optimum_deg=self.rotation_to_optimum_deg,
            translation_to_optimum_deg=self.translation_to_optimum_deg, centre_to_optimum=self.centre_to_optimum,
            num_survivors=self.num_survivors, in_survivor_cube=b(self.in_survivor_cube),
            opt_qw=q[0] if q else None, opt_qx=q[1] if q else None, opt_qy=q[2] if q else None,
            opt_qz=q[3] if q else None, opt_tx=t[0] if t else None, opt_ty=t[1] if t else None,
            opt_tz=t[2] if t else None, cubes=self.cubes, seconds=self.seconds, settings=settings_key,
            certinit_version=version, certificate_status=self.certificate_status,
            certify_max_error_px=self.certify_max_error_px, worst_match_index=self.worst_match_index,
            worst_keypoint1=self.worst_keypoint1, worst_keypoint2=self.worst_keypoint2,
            worst_error_rad=self.worst_error_rad, next_worst_error_rad=self.next_worst_error_rad,
            worst_error_px=self.worst_error_px, next_worst_error_px=self.next_worst_error_px)


def bucket_of(item: AuditItem) -> str:
    """The narrowest summary bucket of an item: within 1 % / 10 % / 2× of optimal, above 2×, or not audited."""
    r = item.ratio
    if r is None:
        return "not_audited"
    for name, lim in BUCKETS:
        if r <= lim:
            return name
    return "above_2x"


# --------------------------------------------------------------------------------------
# one item
# --------------------------------------------------------------------------------------
def _engine_failure(item: AuditItem, e: BaseException, t0: float) -> AuditItem:
    from ..errors import InputError, TooFewCorrespondencesError
    if isinstance(e, TooFewCorrespondencesError):
        item.status = SKIPPED_STATUS
        item.reason = str(e)
    elif isinstance(e, InputError):
        item.status, item.reason = FAILED_STATUS, f"bad input: {e}"
    else:
        item.status, item.reason = FAILED_STATUS, f"{type(e).__name__}: {e}".splitlines()[0]
    item.seconds = time.perf_counter() - t0
    return item


def _check_consistency(item: AuditItem) -> None:
    """A model error below the certified lower bound would be an engine bug: never report it as optimal."""
    lb, me = item.lower_bound_rad, item.model_error_rad
    if lb is not None and me is not None and me < lb * (1 - 1e-9) - 1e-12:
        logger.error("%s %s: the model's error %.6e rad is below the certified lower bound %.6e rad; "
                     "this is an engine bug, the item is marked FAILED", item.kind, item.label, me, lb)
        item.reason = f"inconsistent: model error {me:.6e} < lower bound {lb:.6e} (engine bug)"
        item.status = FAILED_STATUS


def audit_pair(pc, model_pose, settings: AuditSettings, *, focal_px: Optional[float],
               threads: Optional[int] = 1, keep_data: bool = False) -> AuditItem:
    """Audit one pair: ``pc`` its :class:`~certinit.colmap.reader.PairCorrespondences` (stored order), ``model_pose``
    the model's ``cam2_from_cam1`` (pycolmap.Rigid3d, any translation scale). Never raises for per-pair
    problems (they end up in ``status``/``reason``)."""
    import pycolmap

    item = AuditItem(kind=PAIR, item_id=int(pc.pair_id), image_id1=int(pc.image_id1), name1=pc.name1,
                     image_id2=int(pc.image_id2), name2=pc.name2, num_used=pc.num_used,
                     num_dropped=pc.num_dropped, focal_px=focal_px, ratio_floor_rad=settings.gap_abs)
    t0 = time.perf_counter()
    if pc.error is not None:
        item.status, item.reason = SKIPPED_STATUS, pc.error
        return item
    need = max(5, int(settings.min_inliers))
    if pc.num_used < need:
        item.status = SKIPPED_STATUS
        item.reason = f"too few valid correspondences ({pc.num_used} < {need}; {pc.num_dropped} dropped)"
        return item
    R = np.asarray(model_pose.rotation.matrix(), float)
    t = np.asarray(model_pose.translation, float).copy()
    n = float(np.linalg.norm(t))
    if not (n > 1e-12 and math.isfinite(n)):
        item.status, item.reason = FAILED_STATUS, "the model's two cameras have the same centre (zero baseline)"
        return item
    item.model_pose = pycolmap.Rigid3d(pycolmap.Rotation3d(R), t / n)
    try:
        errors = relative_pose_error(R, t, pc.rays1, pc.rays2)
        item.model_error_rad = float(np.max(errors))
        _take_worst_match(item, errors, pc.matches)
        cert = certify_relative_pose(
            pc.rays1, pc.rays2, gap_tol=settings.gap_tol, gap_abs=settings.gap_abs,
            time_limit_s=settings.time_limit_s, threads=threads, initial_pose=item.model_pose,
            # the audit compares the model with the bounds and decides the rotation region itself (verdicts.py):
            # no region stage, so no AMBIGUOUS verdict of certify's thresholds and no extent stage
            region_factor=0.0, bound_extents=False)
    except Exception as e:  # engine failure: reported per item, the run goes on
        return _engine_failure(item, e, t0)
    _take_certificate(item, cert, R, cert.cam2_from_cam1)
    to = np.asarray(cert.translation, float)
    if np.linalg.norm(to) > 1e-12:
        cosang = float(to @ (t / n)) / float(np.linalg.norm(to))
        item.translation_to_optimum_deg = math.degrees(math.acos(max(-1.0, min(1.0, cosang))))
    tau = float(cert.upper_bound_rad) * (1.0 + settings.region_tol)  # = item.upper_bound_rad, set above
    item.region_threshold_rad = tau
    try:
        c_opt = -np.asarray(cert.rotation, float).T @ to  # the certified camera-2 centre (camera-1 frame)
        item.rotation_in_region, item.rotation_best_rad = rotation_region_verdict(
            R, pc.rays1, pc.rays2, tau, item.model_error_rad, centres=[c_opt, -R.T @ (t / n)])
    except Exception as e:  # pragma: no cover - defensive: the verdict stays undecided
        logger.debug("rotation region verdict failed for %s: %s", item.label, e)
    _check_consistency(item)
    if keep_data:
        item.certificate = cert
        item.rays = (pc.rays1, pc.rays2)
    item.seconds = time.perf_counter() - t0
    return item


def _take_worst_match(item: AuditItem, errors: np.ndarray, matches: np.ndarray) -> None:
    """The match with the largest error under the model's pose (the first of equal ones) and the largest error of
    the others."""
    e = np.asarray(errors, float)
    if e.size == 0:
        return
    k = int(np.argmax(e))
    item.worst_match_index = k
    item.worst_keypoint1, item.worst_keypoint2 = int(matches[k, 0]), int(matches[k, 1])
    item.worst_error_rad = float(e[k])
    if e.size > 1:
        item.next_worst_error_rad = float(np.max(np.delete(e, k)))


def _take_certificate(item: AuditItem, cert, model_rotation: np.ndarray, optimum_pose) -> None:
    """Copy a certificate's bounds, status and comparison with the model's rotation onto the item."""
    item.status = cert.status.name
    # an AMBIGUOUS relative pose closes its gap as an OPTIMAL one does (the camera pose has no AMBIGUOUS)
    if not getattr(cert, "gap_reached", cert.status.gap_reached):
        item.reason = f"gap not reached ({cert.status.value})"
    item.lower_bound_rad = float(cert.lower_bound_rad)
    item.upper_bound_rad = float(cert.upper_bound_rad)
    item.optimum_pose = optimum_pose
    item.cubes = int(cert.stats.cubes_tested)
    item.num_survivors = int(len(cert.survivor_half_sides))
    item.in_survivor_cube = rotation_in_survivor_cube(model_rotation, cert.survivor_centres, cert.survivor_half_sides)
    item.rotation_to_optimum_deg = rotation_difference_deg(model_rotation, cert.rotation)


def audit_image(image_id: int, name: str, cam_from_world, points3D: np.ndarray, rays: np.ndarray,
                settings: AuditSettings, *, focal_px: Optional[float], num_dropped: int = 0,
                threads: Optional[int] = 1, keep_data: bool = False) -> AuditItem:
    """Audit one image's pose ``cam_from_world`` (pycolmap.Rigid3d) on its observations: ``points3D`` (N, 3)
    world coordinates of the model, ``rays`` (N, 3) unit bearings in the camera frame. Never raises for
    per-image problems."""
    item = AuditItem(kind=IMAGE, item_id=int(image_id), image_id1=int(image_id), name1=name,
                     num_used=int(points3D.shape[0]), num_dropped=num_dropped, focal_px=focal_px,
                     model_pose=cam_from_world, ratio_floor_rad=settings.gap_abs)
    t0 = time.perf_counter()
    if points3D.shape[0] < MIN_CAMERA_POSE_OBSERVATIONS:
        item.status = SKIPPED_STATUS
        item.reason = (f"too few observations of 3-D points ({points3D.shape[0]} < "
                       f"{MIN_CAMERA_POSE_OBSERVATIONS}; {num_dropped} dropped)")
        return item
    R = np.asarray(cam_from_world.rotation.matrix(), float)
    t = np.asarray(cam_from_world.translation, float).copy()
    item.model_error_rad = float(np.max(camera_pose_errors(R, t, points3D, rays)))
    try:
        cert = certify_camera_pose(
            points3D, rays, gap_tol=settings.gap_tol, gap_abs=settings.gap_abs, time_limit_s=settings.time_limit_s,
            threads=threads, initial_pose=cam_from_world, bound=settings.bound)
    except Exception as e:  # engine failure: reported per item, the run goes on
        return _engine_failure(item, e, t0)
    _take_certificate(item, cert, R, cert.cam_from_world)
    c_model = -R.T @ t
    item.centre_to_optimum = float(np.linalg.norm(c_model - np.asarray(cert.centre, float)))
    tau = float(cert.upper_bound_rad) * (1.0 + settings.region_tol)  # = item.upper_bound_rad, set above
    item.region_threshold_rad = tau
    try:
        item.rotation_in_region, item.rotation_best_rad = camera_rotation_region_verdict(
            R, points3D, rays, tau, item.model_error_rad)
    except Exception as e:  # pragma: no cover - defensive: the verdict stays undecided
        logger.debug("rotation region verdict failed for %s: %s", item.label, e)
    _check_consistency(item)
    if keep_data:
        item.certificate = cert
        item.rays = (points3D, rays)
    item.seconds = time.perf_counter() - t0
    return item
