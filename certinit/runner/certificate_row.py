"""The certificate-table row and, when the write policy passes the pair, the geometry row of one pair result
(:class:`certinit.runner.project.PairResult`): columns in docs/database.md, the written pose in
:mod:`certinit.written_pose`."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any, Dict, Optional

import numpy as np

from ..certificate import CertificateStatus
from ..colmap import writer as dbw
from .._version import __version__
from ..refined_pose import PoseCost
from ..rotations import quat_wxyz_from_matrix
from ..written_pose import COLMAP, COLMAP_OUTSIDE, LINF, REFINED

if TYPE_CHECKING:
    from ..colmap.reader import ColmapProject
    from .pair import CertifySettings, PairResult


#: ``written_pose`` of a pair written back with its kept matches (``certify --repair``, docs/method.md §10)
REPAIRED = "repaired"
#: ``CertifySettings.demote``: INCONSISTENT pairs' rows stored as COLMAP's DEGENERATE (``certify --demote``)
DEMOTE_INCONSISTENT = "inconsistent"
#: ``written_pose`` of a demoted row: certinit changed its config to DEGENERATE, nothing else
DEMOTED = "demoted"
DEMOTED_REASON = ("demoted: stored as COLMAP's DEGENERATE so COLMAP's mappers leave it out (--demote inconsistent; "
                  "certinit restore puts the row back)")


def to_write(project: "ColmapProject", r: "PairResult", settings: "CertifySettings",
             input_sha1: Optional[str]) -> dbw.PairWrite:
    """Certificate row for one pair result, and the geometry when the write policy passes it
    (:meth:`PairResult.geometry_decision`)."""
    settings_key = settings.key()
    write_geometry, reason = r.geometry_decision(settings)
    rec = project.geometries.get(r.pair_id)
    img1, img2 = project.images.get(r.image_id1), project.images.get(r.image_id2)
    ub_px, lb_px = r.px(r.upper_bound_rad), r.px(r.lower_bound_rad)
    cert: Dict[str, Any] = dict(
        pair_id=r.pair_id, image_id1=r.image_id1, image_id2=r.image_id2, image_name1=r.name1,
        image_name2=r.name2, camera_id1=img1.camera_id if img1 else None,
        camera_id2=img2.camera_id if img2 else None, status=r.status, reason=reason,
        num_input=r.num_input, num_used=r.num_used, num_dropped=int(sum(r.dropped.values())),
        dropped_json=json.dumps(r.dropped, sort_keys=True), upper_bound_rad=r.upper_bound_rad,
        lower_bound_rad=r.lower_bound_rad, gap_rad=r.gap_rad, focal_px=r.focal_px,
        upper_bound_px=ub_px, lower_bound_px=lb_px,
        gap_px=(None if ub_px is None or lb_px is None else ub_px - lb_px),  # None iff gap_rad is (focal set)
        initial_upper_bound_rad=r.initial_upper_bound_rad, cubes=r.cubes, seconds=r.seconds,
        threads=r.threads, previous_config=rec.config if rec else None,
        previous_num_inliers=rec.num_inliers if rec else None, input_sha1=input_sha1,
        settings=settings_key, certinit_version=__version__, geometry_written=0,
        max_error_px=r.max_error_px, region_level_rad=r.region_level_rad,
        rotation_extent_deg=r.rotation_extent_deg, translation_extent_deg=r.translation_extent_deg,
        region_pinned=int(r.region_pinned) if r.region_level_rad is not None else None,
        ambiguous=int(r.ambiguous) if r.certificate_status is not None else None,
        witness_cost_rad=r.witness_cost_rad, rotation_extent_achieved_deg=r.rotation_extent_achieved_deg,
        translation_extent_achieved_deg=r.translation_extent_achieved_deg,
        rotation_extent_capped=None if r.extents_complete is None else int(r.rotation_extent_capped),
        translation_extent_capped=None if r.extents_complete is None else int(r.translation_extent_capped),
        extents_complete=None if r.extents_complete is None else int(r.extents_complete),
        gap_reached=None if r.certificate_status is None else int(r.gap_reached))
    cert.update(_outlier_columns(r))
    geometry = None
    R, t = r.rotation, r.translation  # certify_pair sets both or neither
    if r.certificate_status is not None and R is not None and t is not None:
        q = quat_wxyz_from_matrix(R)
        cert.update(qw=q[0], qx=q[1], qy=q[2], qz=q[3], tx=t[0], ty=t[1], tz=t[2])
        if r.witness_rotation is not None and r.witness_translation is not None:
            wq = quat_wxyz_from_matrix(r.witness_rotation)
            wt = r.witness_translation / max(float(np.linalg.norm(r.witness_translation)), 1e-300)
            cert.update(wqw=wq[0], wqx=wq[1], wqy=wq[2], wqz=wq[3], wtx=wt[0], wty=wt[1], wtz=wt[2])
        cert.update(_pose_columns(r))
        repair, why = r.repair_decision(settings)
        if repair and r.outliers is not None and r.matches is not None:
            # The kept matches and the kept set's certified pose (certify --repair): a geometry like any written one
            # (backed up first, undone by restore).
            assert r.kept_rotation is not None and r.kept_translation is not None
            r.written_pose = REPAIRED
            cert.update(written_pose=REPAIRED, geometry_certified=1, reason=why)
            geometry = dbw.encode_geometry(np.asarray(r.matches)[r.outliers.kept], r.kept_rotation,
                                           r.kept_translation, project.camera_of(r.image_id1),
                                           project.camera_of(r.image_id2))
            return dbw.PairWrite(cert=cert, geometry=geometry)
        if settings.repair and r.outliers is not None:
            cert.update(reason=f"{cert['reason']}; {why}" if cert.get("reason") else why)
        if settings.demote == DEMOTE_INCONSISTENT and r.certificate_status is CertificateStatus.INCONSISTENT:
            # COLMAP's row as it is, its config DEGENERATE: COLMAP's mappers leave the pair out; restore undoes it
            r.written_pose = DEMOTED
            cert.update(written_pose=DEMOTED, geometry_certified=0,
                        reason=f"{reason}; {DEMOTED_REASON}" if reason else DEMOTED_REASON)
            return dbw.PairWrite(cert=cert, geometry=dbw.ConfigUpdate(dbw.DEGENERATE))
        if write_geometry:
            choice = r.written_pose_choice()
            r.written_pose = choice.pose
            cert.update(written_pose=choice.pose, geometry_certified=int(choice.certified),
                        reason=choice.reason or cert["reason"])
            written = r.refined if choice.pose == REFINED else None
            if choice.pose in (COLMAP, COLMAP_OUTSIDE) and r.stored_check is not None:
                cert.update(_cost_columns("written", r.stored_check.cost))
            elif written is not None:
                cert.update(_cost_columns("written", written.cost))
            elif choice.pose == LINF:
                cert.update(written_max_error_rad=r.upper_bound_rad)
            if choice.writes_row:
                if r.matches is None:  # certify_pair always keeps them
                    raise ValueError(f"pair {r.name1} {r.name2}: no matches to write with the geometry")
                Rw, tw = (R, t) if written is None else (written.rotation, written.translation)
                geometry = dbw.encode_geometry(r.matches, Rw, tw, project.camera_of(r.image_id1),
                                               project.camera_of(r.image_id2))
        else:
            cert.update(geometry_certified=0)
    return dbw.PairWrite(cert=cert, geometry=geometry)


def _outlier_columns(r: "PairResult") -> Dict[str, Any]:
    """The outlier search's columns (docs/database.md): counts, the proven bound, and the removed matches
    (keypoint indices in the stored order) with their errors at the kept set's pose, worst first."""
    o = r.outliers
    if o is None:
        return {}
    removed = r.removed_matches
    rows = []
    if removed is not None:
        err = o.errors_rad[o.removed]
        for k in sorted(range(len(err)), key=lambda j: -float(err[j]) if np.isfinite(err[j]) else -np.inf):
            e = float(err[k])
            # tan(e)·f is a distance on the image plane only below 90° (a match behind a camera has none)
            px = r.px(e) if np.isfinite(e) and e < 0.5 * np.pi - 1e-9 else None
            rows.append({"match": [int(removed[k][0]), int(removed[k][1])],
                         "error_rad": e if np.isfinite(e) else None, "error_px": px})
    q = quat_wxyz_from_matrix(o.rotation)
    t = o.translation / max(float(np.linalg.norm(o.translation)), 1e-300)
    return dict(oqw=q[0], oqx=q[1], oqy=q[2], oqz=q[3], otx=t[0], oty=t[1], otz=t[2],
                outlier_status=o.status.name, max_outliers=o.max_outliers, outliers=o.outlier_count,
                kept=o.kept_count, max_inliers_bound=o.max_inliers_bound, removed_json=json.dumps(rows),
                outlier_seconds=o.elapsed_s, kept_status=r.kept_status,
                kept_upper_bound_px=r.px(r.kept_upper_bound_rad), kept_lower_bound_px=r.px(r.kept_lower_bound_rad))


def _cost_columns(prefix: str, cost: PoseCost) -> Dict[str, Any]:
    return {f"{prefix}_max_error_rad": cost.max_error_rad, f"{prefix}_cost": cost.robust_cost,
            f"{prefix}_rms_residual_rad": cost.rms_residual_rad}


def _pose_columns(r: "PairResult") -> Dict[str, Any]:
    """The refined pose and the stored pose's costs (certificate-table columns; docs/database.md)."""
    out: Dict[str, Any] = {}
    if r.refined is not None:
        q = quat_wxyz_from_matrix(r.refined.rotation)
        tr = r.refined.translation
        out.update(rqw=q[0], rqx=q[1], rqy=q[2], rqz=q[3], rtx=tr[0], rty=tr[1], rtz=tr[2],
                   lsq_residual=r.refined.cost.residual, lsq_scale_rad=r.refined.cost.scale_rad,
                   lsq_dof=r.refined.cost.dof)
        out.update(_cost_columns("refined", r.refined.cost))
    if r.stored_check is not None:
        out.update(_cost_columns("colmap", r.stored_check.cost))
        out.update(colmap_rotation_from_linf_deg=r.stored_check.rotation_from_linf_deg,
                   colmap_translation_from_linf_deg=r.stored_check.translation_from_linf_deg)
    return out
