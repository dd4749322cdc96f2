"""Certified L∞ camera (absolute) pose from 2D–3D observations (typed wrapper of the native engine).

Frames follow pycolmap: ``cam_from_world`` maps world coordinates to camera coordinates, x_cam = R X + t;
the camera centre is C = −Rᵀt. The error of observation i is the angle between its unit bearing v_i and
R X_i + t (radians); the pose's cost is the largest of them. A point is in front of the camera iff its angle
is below π/2, so any pose with cost < π/2 has every point in front.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

import certinit._core as _core
from .certificate import CertificateStatus, CertifiedBounds, SearchStats
from .errors import InputError, TooFewCorrespondencesError, engine_input
from .inputs import check_rays

logger = logging.getLogger("certinit")

#: The camera pose has 6 degrees of freedom; 3 points leave it finitely ambiguous, 4 are the least we accept.
MIN_OBSERVATIONS = 4
BOUNDS = ("first", "zeroth")
#: every setting of a camera-pose certificate at the engine's default (``certinit._core.CameraPoseSettings``,
#: engine/src/abspose/settings.rs): :func:`certify_camera_pose`'s keywords read their defaults from it
DEFAULTS = _core.CameraPoseSettings()


@dataclass(frozen=True)
class CameraPoseCertificate(CertifiedBounds):
    """Result of :func:`certify_camera_pose`.

    ``upper_bound_rad`` is the exactly recomputed L∞ error of ``cam_from_world`` (max of ``errors_rad``); no
    camera pose has an L∞ error below ``lower_bound_rad`` on these observations.
    """

    cam_from_world: Any  # pycolmap.Rigid3d
    rotation: np.ndarray
    translation: np.ndarray
    centre: np.ndarray
    upper_bound_rad: float
    lower_bound_rad: float
    status: CertificateStatus
    errors_rad: np.ndarray
    stats: SearchStats
    survivor_centres: np.ndarray
    """Angle-axis centres of the rotation cubes (of the cam_from_world rotation) not excluded at the end."""
    survivor_half_sides: np.ndarray
    elapsed_s: float
    num_correspondences: int
    bound: str
    undecided_cubes: int = 0
    """Cube tests the solver could not decide (kept alive, which is always safe)."""
    settings: dict = field(default_factory=dict)


def camera_pose_errors(cam_from_world: Any, points3D: Any, rays: Any) -> np.ndarray:
    """Exact angular errors (radians) of a pose: ∠(v_i, R X_i + t) for each observation."""
    x = _check_points(points3D)
    r = check_rays("rays", rays, True)
    rot = np.asarray(cam_from_world.rotation.matrix(), dtype=np.float64)
    centre = -rot.T @ np.asarray(cam_from_world.translation, dtype=np.float64)
    with engine_input():
        return np.asarray(_core.camera_pose_errors(rot, centre, x, r))


def _check_points(points3D: Any) -> np.ndarray:
    arr = np.asarray(points3D, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"points3D must have shape (N, 3), got {arr.shape}")
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        raise InputError(f"points3D has {int(bad.sum())} non-finite rows (first: row {int(np.argmax(bad))})")
    return np.ascontiguousarray(arr)


def _pnp_start(points3D: np.ndarray, rays: np.ndarray) -> Optional[tuple[np.ndarray, np.ndarray]]:
    """A starting pose (R, C) from pycolmap's P3P LO-RANSAC, through a virtual pinhole camera looking along the
    mean ray (only when every ray is within 80° of it), or None."""
    import pycolmap

    mean = rays.mean(axis=0)
    if np.linalg.norm(mean) < 1e-9:
        return None
    z = mean / np.linalg.norm(mean)
    if (rays @ z).min() < np.cos(np.radians(80.0)):
        return None
    # Rotation Q taking z to the optical axis: rows (x, y, z) of an orthonormal frame.
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    q = np.stack([x, np.cross(z, x), z])
    local = rays @ q.T
    focal = 1000.0
    xy = focal * local[:, :2] / local[:, 2:3]
    camera = pycolmap.Camera.create_from_model_id(0, pycolmap.CameraModelId.PINHOLE, focal, 1, 1)
    camera.params = [focal, focal, 0.0, 0.0]
    opts = pycolmap.AbsolutePoseEstimationOptions()
    opts.ransac.max_error = 12.0
    opts.ransac.random_seed = 0
    try:
        est = pycolmap.estimate_absolute_pose(xy, points3D, camera, opts)
    except Exception as exc:  # an estimator failure only costs a starting candidate
        logger.debug("P3P start failed: %s", exc)
        return None
    if not est:
        return None
    pose = est["cam_from_world"]
    rot_local = np.asarray(pose.rotation.matrix())
    rot = q.T @ rot_local
    centre = -rot_local.T @ np.asarray(pose.translation)
    return rot, centre


def certify_camera_pose(
    points3D: Any,
    rays: Any,
    *,
    gap_tol: float = DEFAULTS.gap_tol,
    gap_abs: float = DEFAULTS.gap_abs,
    time_limit_s: float = DEFAULTS.time_limit_s,
    threads: Optional[int] = None,
    initial_pose: Any = None,
    bound: str = DEFAULTS.bound,
    max_cubes: Optional[int] = DEFAULTS.max_cubes,
    normalize: bool = True,
) -> CameraPoseCertificate:
    """Globally optimal L∞ camera pose from 2D–3D observations, with a certified lower bound.

    Args:
        points3D: (N, 3) world points (any length unit: the error is an angle).
        rays: (N, 3) bearings in the camera frame (unit vectors; non-unit rows are normalised when
            ``normalize``), row i observing ``points3D[i]``.
        gap_tol: stop when UB − LB ≤ max(gap_abs, gap_tol·UB) (relative, dimensionless).
        gap_abs: absolute gap tolerance in radians.
        time_limit_s: wall-clock limit of the search (seconds); on expiry the status says so and the bounds
            are still valid.
        threads: worker threads (None: all cores). Results do not depend on this number.
        initial_pose: optional ``pycolmap.Rigid3d`` cam_from_world estimate (e.g. the model's pose), used as a
            starting candidate. pycolmap's P3P RANSAC and a direct linear estimate add more.
        bound: ``"first"`` (first-order rotation model, paper §5; default) or ``"zeroth"`` (cones widened by
            √3σ, paper §4.2).
        max_cubes: budget of cube tests (None: unlimited).
        normalize: normalise non-unit rays (True) or reject them with :class:`InputError` (False).

    Returns:
        A :class:`CameraPoseCertificate`; per-observation angular errors in radians.
    """
    import pycolmap

    name: Any = bound  # any string: the engine checks the name
    with engine_input():  # the engine's checks: the bound's name, the gaps, the time limit
        settings = _core.CameraPoseSettings(
            gap_tol=float(gap_tol), gap_abs=float(gap_abs), time_limit_s=float(time_limit_s), bound=name,
            max_cubes=None if max_cubes is None else int(max_cubes))
    if threads is not None and threads < 1:
        raise InputError("threads must be ≥ 1 or None")
    x = _check_points(points3D)
    r = check_rays("rays", rays, normalize)
    if x.shape[0] != r.shape[0]:
        raise InputError(f"points3D has {x.shape[0]} rows but rays has {r.shape[0]}")
    if x.shape[0] < MIN_OBSERVATIONS:
        raise TooFewCorrespondencesError(
            f"{x.shape[0]} observations given; the camera pose needs at least {MIN_OBSERVATIONS}"
        )
    starts: list[tuple[np.ndarray, np.ndarray]] = []
    if initial_pose is not None:
        rot = np.asarray(initial_pose.rotation.matrix(), dtype=np.float64)
        t = np.asarray(initial_pose.translation, dtype=np.float64)
        if rot.shape != (3, 3) or not np.isfinite(rot).all() or not np.isfinite(t).all():
            raise InputError("initial_pose has an invalid rotation or translation")
        starts.append((rot, -rot.T @ t))
    pnp = _pnp_start(x, r)
    if pnp is not None:
        starts.append(pnp)
    init_r = np.ascontiguousarray(np.array([s[0] for s in starts]).reshape(-1, 3, 3))
    init_c = np.ascontiguousarray(np.array([s[1] for s in starts]).reshape(-1, 3))
    t0 = time.perf_counter()
    with engine_input():
        out = _core.certify_camera_pose(x, r, init_r, init_c, settings, threads)
    elapsed = time.perf_counter() - t0
    rot = np.asarray(out.R)
    centre = np.asarray(out.C)
    translation = -rot @ centre
    pose = pycolmap.Rigid3d(pycolmap.Rotation3d(rot), translation)
    stats = SearchStats.from_engine(out)
    surv = np.asarray(out.survivors).reshape(-1, 4)
    cert = CameraPoseCertificate(
        cam_from_world=pose, rotation=rot, translation=translation, centre=centre,
        upper_bound_rad=float(out.upper), lower_bound_rad=float(out.lower),
        status=CertificateStatus(out.status), errors_rad=np.asarray(out.errors), stats=stats,
        survivor_centres=surv[:, :3].copy(), survivor_half_sides=surv[:, 3].copy(), elapsed_s=elapsed,
        num_correspondences=int(x.shape[0]), bound=bound, undecided_cubes=int(out.undecided),
        settings=settings.as_dict(),
    )
    logger.debug(
        "certified camera pose from %d observations: UB %.3e LB %.3e (%s) in %.3f s, %d cubes",
        cert.num_correspondences, cert.upper_bound_rad, cert.lower_bound_rad, cert.status.value, elapsed,
        stats.cubes_tested,
    )
    return cert
