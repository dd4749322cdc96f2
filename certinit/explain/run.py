"""Why one pair got the certificate it got (``certinit explain DATABASE --pair NAME1 NAME2 --out DIR``).

The pair's verified inlier matches are read, cleaned and unprojected exactly as ``certinit certify`` does
(:func:`certinit.colmap.reader.pair_correspondences`) and certified again, in memory, through the same call
(:func:`certinit.runner.project.certify_correspondences`) with the settings stored in the pair's certificate row
(``certinit_certificates.settings``), or certify's defaults when the pair has no row yet. The database is only
read (a snapshot for pycolmap, a read-only SQLite connection for the certificate row): nothing is ever written
to it.

What is explained (:class:`PairExplanation`, ``explain.json`` and ``verdict.txt`` in the output directory):

* the verdict: OPTIMAL / AMBIGUOUS / INCONSISTENT / a limit, and why, in one paragraph;
* the search phases: cubes tested, pruned, split untested and surviving per subdivision depth
  (:class:`PhaseRow`), and the rotation volume left (cubic radians of angle-axis space,
  ``survived · (2·half_side)³``);
* the certified region: the proven extents (degrees) at level L = region_factor × UB, and a sample of the
  region itself — rotations ``exp(ω) · R*`` (``ω`` in radians, ``R*`` = the certified cam2_from_cam1 rotation)
  whose best translation reaches L, found by bisection along random directions with the engine's exact
  fixed-rotation optimum; each such pose's baseline direction (camera-2 centre in the camera-1 frame) too;
* the error profile: the exact L∞ error of every used correspondence under the certified pose (radians, and
  pixels as ``tan(angle) · f`` at the pair's mean focal length f), worst first, against LB, UB, L and τ.

Plots (``phases.png``, ``region.png``, ``errors.png``, and with images ``epipolar.png``) are drawn by
:mod:`certinit.explain.plots`, which imports matplotlib / OpenCV only inside its functions. The record and its text
and JSON are :mod:`certinit.explain.report`'s (:mod:`certinit.explain` re-exports its names).

Frames: ``cam2_from_cam1`` maps camera-1 coordinates to camera-2 coordinates, x2 = R x1 + t, |t| = 1; camera 1
is the pair's first image in COLMAP's stored order (image_id1 < image_id2), whatever order the user wrote.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import time
from typing import Any, Dict, List, Optional, Tuple, Union

import numpy as np

from ..colmap.reader import (CONFIG_NAMES)
from ..bounds_view import extent_bounded, fmt_extent
from ..certificate import CertificateStatus
from ..colmap.pairs import read_pair
from ..colmap.writer import backed_up_configs, stored_certificate
from ..errors import ExplainError, InputError
from .report import DEFAULT_WORST, PairExplanation, PhaseRow, RegionSample, fmt_deg
from ..rotations import rotation_exp, rotation_log

logger = logging.getLogger("certinit")

#: random directions sampled for the region's boundary
REGION_DIRECTIONS = 96

#: seconds between the region sample's progress lines (INFO, through the ``certinit`` logger)
PROGRESS_EVERY_S = 2.0


# ----------------------------------------------------------------------------------------------
# rotations (``rotation_exp``, ``rotation_log``: :mod:`certinit.rotations`)
# ----------------------------------------------------------------------------------------------
def rotation_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle (degrees) of the rotation between ``Ra`` and ``Rb``."""
    c = (float(np.trace(Ra.T @ Rb)) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na < 1e-12 or nb < 1e-12:
        return float("nan")
    return math.degrees(math.acos(max(-1.0, min(1.0, float(a @ b) / (na * nb)))))


def sample_region(rotation: np.ndarray, centre: np.ndarray, rays1: np.ndarray, rays2: np.ndarray,
                  level_rad: float, max_radius_rad: float, *, directions: int = REGION_DIRECTIONS,
                  steps: int = 10, seed: int = 0, time_budget_s: float = 10.0,
                  extra_directions: Optional[np.ndarray] = None) -> RegionSample:
    """Boundary points of {R : min over baselines of the exact L∞ error ≤ ``level_rad``} around ``rotation``.

    Along each of ``directions`` random unit directions u (angle-axis), s ∈ [0, ``max_radius_rad``] is bisected
    for the largest s at which R = exp(s·u)·``rotation`` still has a baseline reaching the level (the engine's
    exact fixed-rotation optimum, :func:`certinit._core.fixed_rotation_optimum`; its upper value is an achieved
    cost, so every returned point is a pose of the region). The region need not be star-shaped: these are
    inner points of it, so the largest offsets are lower bounds on the true extents. ``centre``: the certified
    unit baseline (camera-2 centre in the camera-1 frame). ``extra_directions`` (K, 3) are bisected first (the
    witness's direction). Angles in radians."""
    import certinit._core as _core

    rng = np.random.default_rng(seed)
    u = rng.normal(size=(directions, 3))
    if extra_directions is not None and len(extra_directions):
        u = np.vstack([np.asarray(extra_directions, float).reshape(-1, 3), u])
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    t_start = time.perf_counter()
    t_end = t_start + time_budget_s
    last_log = t_start
    logger.info("sampling the region's boundary: %d directions, at most %.0f s (--no-region-sample skips it)",
                len(u), time_budget_s)
    offs, cdirs, costs = [], [], []

    def cost_at(w: np.ndarray) -> Tuple[float, np.ndarray]:
        R = rotation_exp(w) @ rotation
        _lo, hi, c, _ok = _core.fixed_rotation_optimum(np.ascontiguousarray(R), rays1, rays2, 1e-6)
        return float(hi), np.asarray(c, float)

    for k, d in enumerate(u):
        now = time.perf_counter()
        if now > t_end:
            logger.info("region sample: time budget (%.0f s) reached after %d of %d directions", time_budget_s, k,
                        len(u))
            break
        if now - last_log >= PROGRESS_EVERY_S:
            logger.info("region sample: %d/%d directions, %.1f s", k, len(u), now - t_start)
            last_log = now
        lo, hi = 0.0, float(max_radius_rad)
        best: Optional[Tuple[float, float, np.ndarray]] = None
        cost_hi, c_hi = cost_at(hi * d)
        if cost_hi <= level_rad:
            best = (hi, cost_hi, c_hi)
        else:
            for _ in range(steps):
                mid = 0.5 * (lo + hi)
                cm, cc = cost_at(mid * d)
                if cm <= level_rad:
                    lo, best = mid, (mid, cm, cc)
                else:
                    hi = mid
        if best is not None:
            s, cm, cc = best
            offs.append(s * d)
            cdirs.append(cc / max(np.linalg.norm(cc), 1e-15))
            costs.append(cm)
    logger.info("region sample: %d boundary poses in %.1f s", len(offs), time.perf_counter() - t_start)
    offs_a = np.asarray(offs, float).reshape(-1, 3)
    cd = np.asarray(cdirs, float).reshape(-1, 3)
    base = [_angle_deg(c, centre) for c in cd]
    rot_deg = np.degrees(np.linalg.norm(offs_a, axis=1)) if len(offs_a) else np.zeros(0)
    return RegionSample(level_rad=float(level_rad), rotation_offsets_rad=offs_a,
                        baseline_offsets_deg=np.asarray(base, float), baseline_dirs=cd,
                        costs_rad=np.asarray(costs, float),
                        max_rotation_deg=float(rot_deg.max()) if len(rot_deg) else 0.0,
                        max_baseline_deg=float(np.nanmax(base)) if len(base) and np.isfinite(base).any() else 0.0)


# ----------------------------------------------------------------------------------------------
# reading the pair
# ----------------------------------------------------------------------------------------------
def _settings_from_row(row: Optional[Dict[str, Any]]):
    """CertifySettings of a stored row (unknown keys ignored), or certify's defaults."""
    from ..runner.pair import CertifySettings
    if row is None or not row.get("settings"):
        return CertifySettings(), "defaults"
    try:
        stored = json.loads(row["settings"])
    except (TypeError, ValueError):
        logger.warning("the stored settings of this pair are not JSON; using certify's defaults")
        return CertifySettings(), "defaults"
    try:
        return CertifySettings.from_stored(stored), "stored certificate"
    except TypeError:  # pragma: no cover - defensive
        return CertifySettings(), "defaults"


def _quat_wxyz(R: np.ndarray) -> List[float]:
    from ..rotations import quat_wxyz_from_matrix
    return [float(v) for v in quat_wxyz_from_matrix(R)]


def _verdict(ex: PairExplanation, settings, above_max_error: bool) -> str:
    """One paragraph: the status and why."""
    px = ex.px
    f = lambda a: "n/a" if px(a) is None else f"{px(a):.2f} px"  # noqa: E731
    n = ex.num_used
    st = ex.status
    status = CertificateStatus.of(st)
    if status is CertificateStatus.INCONSISTENT:
        worst = ex.worst(3)
        return (f"proven: no calibrated relative pose fits all {n} correspondences within tau = "
                f"{f(ex.max_error_rad)} (lower bound {f(ex.lower_bound_rad)} >= tau). Wrong intrinsics, an "
                f"uncalibrated/planar configuration forced into a calibrated model, mismatches or two motions; the "
                f"worst correspondences under the best pose found are at "
                + ", ".join(f(w["error_rad"]) for w in worst) + ".")
    if status is CertificateStatus.AMBIGUOUS:
        return (f"a witness pose {fmt_deg(ex.witness_rotation_deg)} away in rotation and "
                f"{fmt_deg(ex.witness_baseline_deg)} in baseline direction fits every correspondence within "
                f"{f(ex.witness_cost_rad)} <= L = {settings.region_factor:g} x UB = {f(ex.region_level_rad)} "
                f"(thresholds {settings.max_rotation_extent_deg:g}° / {settings.max_translation_extent_deg:g}°): "
                f"many poses fit these {n} inliers about equally well (pure rotation, a plane, a narrow field of "
                "view, few or clustered points), so the minimax pose is not more right than the witness.")
    if status is CertificateStatus.OPTIMAL:
        s = (f"the certified L-infinity optimum of {n} correspondences: UB {f(ex.upper_bound_rad)}, "
             f"LB {f(ex.lower_bound_rad)} (no pose does better than LB).")
        if extent_bounded(ex.rotation_extent_deg) or extent_bounded(ex.translation_extent_deg):
            s += (f" Every pose within L = {f(ex.region_level_rad)} is within "
                  f"{fmt_extent(ex.rotation_extent_deg, '.3f')} in rotation and "
                  f"{fmt_extent(ex.translation_extent_deg, '.3f')} in baseline direction of it"
                  + (": pinned down." if ex.region_pinned else
                     f": not pinned down (thresholds {settings.max_rotation_extent_deg:g}° / "
                     f"{settings.max_translation_extent_deg:g}°)."))
        if above_max_error:
            s += f" Its UB is above tau = {settings.max_error_px:g} px."
        return s
    return (f"the search stopped at a limit ({st}) before a decision; the bounds are valid: UB "
            f"{f(ex.upper_bound_rad)}, LB {f(ex.lower_bound_rad)}. More --time-limit may decide it.")


def _outlier_account(pc, settings, focal: float, threads: Optional[int], cert: Any, project) -> Dict[str, Any]:
    """The outlier search of the pair (``settings.max_outliers``; docs/method.md §10) in plain JSON types: counts,
    the proven bound, the kept set's certificate and every removed match (match index, keypoints, pixels, error at
    the kept set's pose), worst first."""
    from ..runner.pair import certify_with_settings_outliers

    oc = certify_with_settings_outliers(pc, settings, focal_px=focal, threads=threads, start=cert.cam2_from_cam1)
    o = oc.outliers
    kp1, kp2 = project.keypoints[pc.image_id1], project.keypoints[pc.image_id2]
    removed = []
    for i in sorted(o.removed.tolist(), key=lambda j: -float(o.errors_rad[j])):
        e = float(o.errors_rad[i])
        k1, k2 = int(pc.matches[i, 0]), int(pc.matches[i, 1])
        removed.append({"index": int(i), "keypoint1": k1, "keypoint2": k2,
                        "xy1_px": [float(v) for v in kp1[k1]], "xy2_px": [float(v) for v in kp2[k2]],
                        "error_rad": e, "error_px": math.tan(e) * focal if e < 0.5 * math.pi - 1e-9 else None})
    kept = o.kept_count >= 5
    return {"status": o.status.name, "max_outliers": o.max_outliers, "kept": o.kept_count,
            "outliers": o.outlier_count, "max_inliers_bound": o.max_inliers_bound, "seconds": o.elapsed_s,
            "cubes": o.cubes_tested, "kept_status": oc.status.name if kept else None,
            "kept_upper_bound_px": math.tan(oc.upper_bound_rad) * focal if kept else None,
            "kept_lower_bound_px": math.tan(oc.lower_bound_rad) * focal if kept else None, "removed": removed}


def explain_pair(database: str, name1: Union[str, int], name2: Union[str, int], *,
                 time_limit_s: Optional[float] = None, threads: Optional[int] = None,
                 region_sample: bool = True, max_outliers: Optional[int] = None) -> PairExplanation:
    """Certify one pair again, in memory, and explain the result (see the module docstring).

    ``name1``/``name2``: image names or ids, either order. ``time_limit_s`` overrides the stored/default time
    limit (seconds); ``max_outliers`` the stored/default outlier cap (None: the stored setting, which is usually
    none). Never writes to ``database``. Raises :class:`ExplainError` (and certinit's database errors)
    with one-line messages."""
    from ..runner.pair import PairResult, certify_correspondences, pair_focal_px


    project, pc = read_pair(database, name1, name2)
    # COLMAP's own config: for a row certinit rewrote (CALIBRATED), the one of the row it replaced
    colmap_config = backed_up_configs(os.fspath(database)).get(pc.pair_id, pc.config)
    row = stored_certificate(os.fspath(database), pc.pair_id)
    settings, source = _settings_from_row(row)
    if time_limit_s is not None:
        settings = dataclasses.replace(settings, time_limit_s=float(time_limit_s))
    if max_outliers is not None:
        settings = dataclasses.replace(settings, max_outliers=int(max_outliers))
    focal = pair_focal_px(project, pc.image_id1, pc.image_id2)
    t0 = time.perf_counter()
    try:
        cert = certify_correspondences(pc, settings, focal_px=focal, threads=threads)
    except InputError as e:
        raise ExplainError(f"{database}: pair {pc.name1} {pc.name2}: {e}") from None
    seconds = time.perf_counter() - t0
    # the write decision exactly as certify takes it
    pr = PairResult(
        pair_id=pc.pair_id, image_id1=pc.image_id1, image_id2=pc.image_id2, name1=pc.name1, name2=pc.name2,
        status=cert.status.name, num_input=pc.num_input, num_used=pc.num_used, focal_px=focal)
    pr.take_certificate(cert)
    pr.measure_stored_pose(pc)
    outliers = None
    if settings.max_outliers is not None and pr.above_max_error:
        outliers = _outlier_account(pc, settings, focal, threads, cert, project)
    # the pose as take_certificate stored it (rotation, unit translation), typed as set
    rotation = np.asarray(cert.rotation, float)
    t = np.asarray(cert.translation, float)
    nt = float(np.linalg.norm(t))
    translation = t / nt if nt > 1e-12 else np.zeros(3)
    written, reason = pr.geometry_decision(settings)
    choice = pr.written_pose_choice() if written else None

    # survived counts the cubes split without a test too (engine: bnb/search.rs), so pruned = tested - (survived -
    # untested), the sum of the engine's pruned_* counters
    phases = [PhaseRow(depth=p.depth, half_side_rad=p.half_side_rad, tested=p.tested, survived=p.survived,
                       pruned=p.pruned_strip + p.pruned_lp + p.pruned_lazy + p.pruned_coupled,
                       untested=p.split_untested, volume_rad3=p.survived * (2.0 * p.half_side_rad) ** 3,
                       seconds=p.seconds) for p in cert.stats.phases]
    kp1, kp2 = project.keypoints[pc.image_id1], project.keypoints[pc.image_id2]
    tau = cert.consistency_level_rad  # τ in radians, as the pair was certified at (CertifySettings.max_error_rad)
    ex = PairExplanation(
        database=os.fspath(database), pair_id=pc.pair_id, image_id1=pc.image_id1, image_id2=pc.image_id2,
        name1=pc.name1, name2=pc.name2, config=CONFIG_NAMES.get(colmap_config, str(colmap_config)),
        num_input=pc.num_input, num_used=pc.num_used, dropped=dict(pc.dropped), focal_px=float(focal),
        settings=settings.as_dict(), settings_source=source, status=cert.status.name, verdict="",
        upper_bound_rad=float(cert.upper_bound_rad), lower_bound_rad=float(cert.lower_bound_rad),
        initial_upper_bound_rad=float(cert.stats.initial_upper_bound_rad), max_error_rad=tau,
        region_level_rad=pr.region_level_rad, rotation_extent_deg=pr.rotation_extent_deg,
        translation_extent_deg=pr.translation_extent_deg, region_pinned=pr.region_pinned,
        ambiguous=pr.ambiguous, witness_rotation_deg=pr.witness_rotation_deg,
        witness_baseline_deg=pr.witness_translation_deg, witness_cost_rad=pr.witness_cost_rad,
        geometry_written_now=bool(written and choice is not None and choice.writes_row),
        not_written_reason=reason if choice is None else choice.reason,
        written_pose=None if choice is None else choice.pose,
        refined_error_rad=None if pr.refined is None else pr.refined.max_error_rad,
        refined_rms_rad=None if pr.refined is None else pr.refined.cost.rms_residual_rad,
        stored_error_rad=None if pr.stored_check is None else pr.stored_check.cost.max_error_rad,
        stored_rms_rad=None if pr.stored_check is None else pr.stored_check.cost.rms_residual_rad,
        rotation_wxyz=_quat_wxyz(rotation), translation=[float(v) for v in translation],
        cubes=int(cert.stats.cubes_tested), seconds=seconds, phases=phases,
        errors_rad=np.asarray(cert.errors_rad, float), matches=pc.matches,
        points1_px=kp1[pc.matches[:, 0].astype(np.int64)], points2_px=kp2[pc.matches[:, 1].astype(np.int64)],
        rotation=rotation, witness_rotation=pr.witness_rotation, witness_translation=pr.witness_translation,
        camera1=project.camera_of(pc.image_id1), camera2=project.camera_of(pc.image_id2))
    ex.outliers = outliers
    ex.verdict = _verdict(ex, settings, pr.above_max_error)
    if row is not None:
        keep = ("status", "reason", "upper_bound_rad", "lower_bound_rad", "upper_bound_px", "lower_bound_px",
                "rotation_extent_deg", "translation_extent_deg", "geometry_written", "written_pose",
                "geometry_certified", "num_used", "cubes", "seconds",
                "certinit_version", "created_at")
        ex.stored = {k: row.get(k) for k in keep if k in row}
        ub, lb = row.get("upper_bound_rad"), row.get("lower_bound_rad")
        gap = max(settings.gap_abs, settings.gap_tol * ex.upper_bound_rad)
        same = row.get("status") == ex.status
        if same and ub is not None and lb is not None:
            same = abs(float(ub) - ex.upper_bound_rad) <= 2 * gap + 1e-12 and \
                float(lb) <= ex.upper_bound_rad + 1e-12 and ex.lower_bound_rad <= float(ub) + 1e-12
        ex.agrees_with_stored = bool(same)
    if region_sample and ex.region_level_rad is not None and math.isfinite(ex.region_level_rad):
        radius = ex.rotation_extent_deg if ex.rotation_extent_deg is not None else float("nan")
        if ex.witness_rotation_deg is not None:
            radius = max(radius if math.isfinite(radius) else 0.0, 1.5 * ex.witness_rotation_deg)
        if not math.isfinite(radius) or radius <= 0:
            radius = 2.0 * settings.max_rotation_extent_deg
        radius = min(math.radians(radius) * 1.05, math.pi / 2)
        centre = -rotation.T @ translation
        extra = None
        if pr.witness_rotation is not None:
            w = rotation_log(pr.witness_rotation @ rotation.T)
            if np.linalg.norm(w) > 1e-12:
                extra = np.vstack([w, -w])
        ex.region = sample_region(rotation, centre, pc.rays1, pc.rays2, ex.region_level_rad, radius,
                                  extra_directions=extra)
    logger.debug("explain %s %s: %s in %.2f s", pc.name1, pc.name2, ex.status, seconds)
    return ex


def write_outputs(ex: PairExplanation, out_dir: str, *, images_dir: Optional[str] = None, plots: bool = True,
                  worst: int = DEFAULT_WORST) -> List[str]:
    """Write ``verdict.txt``, ``explain.json`` and (``plots``) the PNGs into ``out_dir``; with ``images_dir`` the
    worst correspondences and their epipolar curves over both images (``epipolar.png``). Returns the paths."""
    os.makedirs(out_dir, exist_ok=True)
    paths: List[str] = []
    if plots:
        from . import plots as xp
        paths.append(xp.plot_phases(ex, os.path.join(out_dir, "phases.png")))
        paths.append(xp.plot_region(ex, os.path.join(out_dir, "region.png")))
        paths.append(xp.plot_errors(ex, os.path.join(out_dir, "errors.png")))
    if images_dir is not None:
        from . import plots as xp
        paths.append(xp.draw_epipolar(ex, images_dir, os.path.join(out_dir, "epipolar.png"), worst=worst))
    txt = os.path.join(out_dir, "verdict.txt")
    js = os.path.join(out_dir, "explain.json")
    paths += [txt, js]
    ex.files = [os.path.basename(p) for p in paths]
    with open(txt, "w", encoding="utf-8") as fh:
        fh.write(ex.text(worst))
    with open(js, "w", encoding="utf-8") as fh:
        json.dump(ex.to_json(worst), fh, indent=1, allow_nan=True)
        fh.write("\n")
    return paths
