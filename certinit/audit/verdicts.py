"""How an audit scores and judges a model pose: exact L∞ errors and the near-optimal rotation region.

The functions of :mod:`certinit.audit`'s per-item work (:mod:`certinit.audit.item`): the model's exact error on
the data (:func:`relative_pose_error`, :func:`camera_pose_errors`), the best known error with a given rotation
and the region verdicts (inside / outside / undecided, see :mod:`certinit.audit`). Angles are radians.
"""

from __future__ import annotations

import logging
import math
from typing import Optional, Sequence, Tuple

import numpy as np

logger = logging.getLogger("certinit")

def rotation_difference_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle (degrees) of the rotation ``Ra Rbᵀ`` between ``Ra`` and ``Rb``."""
    c = (np.trace(np.asarray(Ra) @ np.asarray(Rb).T) - 1.0) * 0.5
    return math.degrees(math.acos(max(-1.0, min(1.0, float(c)))))


def relative_pose_error(rotation: np.ndarray, translation: np.ndarray, rays1: np.ndarray,
                        rays2: np.ndarray) -> np.ndarray:
    """Exact per-correspondence L∞ errors (radians) of ``cam2_from_cam1 = (R, t)`` (x2 = R x1 + t, any |t| > 0),
    computed by the engine (``certinit._core.exact_errors`` with the unit camera-2 centre c = −Rᵀt/|t|)."""
    import certinit._core as _core
    R = np.ascontiguousarray(rotation, dtype=np.float64)
    t = np.asarray(translation, dtype=np.float64)
    n = float(np.linalg.norm(t))
    if not n > 0 or not math.isfinite(n):
        raise ValueError("zero baseline: the relative pose has no translation direction")
    c = np.ascontiguousarray(-R.T @ t / n)
    return np.asarray(_core.exact_errors(R, c, np.ascontiguousarray(rays1, np.float64),
                                         np.ascontiguousarray(rays2, np.float64)))


def camera_pose_errors(rotation: np.ndarray, translation: np.ndarray, points3D: np.ndarray,
                       rays: np.ndarray) -> np.ndarray:
    """Per-observation angles (radians) ∠(v_i, R X_i + t) of ``cam_from_world = (R, t)``; a point behind the
    camera has an angle ≥ π/2 (never better than 90°). The engine's exact errors (the same function as the public
    :func:`certinit.camera_pose_errors`, which takes a ``pycolmap.Rigid3d``): one definition, also at a point on
    the camera centre."""
    import certinit._core as _core

    rot = np.ascontiguousarray(rotation, dtype=np.float64)
    centre = -rot.T @ np.asarray(translation, dtype=np.float64)
    return np.asarray(_core.camera_pose_errors(rot, np.ascontiguousarray(centre),
                                               np.ascontiguousarray(points3D, dtype=np.float64),
                                               np.ascontiguousarray(rays, dtype=np.float64)))


def best_error_with_rotation(rotation: np.ndarray, rays1: np.ndarray, rays2: np.ndarray,
                             centres: Sequence[np.ndarray] = ()) -> Tuple[float, Optional[np.ndarray]]:
    """(smallest exactly scored L∞ error found with rotation R, its unit camera-2 centre c) over the engine's
    fixed-rotation witness and the candidate centres ``centres`` (camera-1 frame). Every value is an achieved
    cost (``_core.exact_errors``), so it is an upper bound of the true best error with R; (inf, None) if none.
    The fixed-rotation bisection's own lower end is not used (it is not needed for a sound verdict)."""
    import certinit._core as _core
    R = np.ascontiguousarray(rotation, dtype=np.float64)
    r1 = np.ascontiguousarray(rays1, np.float64)
    r2 = np.ascontiguousarray(rays2, np.float64)
    cands = [np.asarray(c, float) for c in centres]
    try:
        cands.append(np.asarray(_core.fixed_rotation_optimum(R, r1, r2)[2], float))
    except Exception as e:  # the witness is only one candidate
        logger.debug("fixed-rotation optimum failed: %s", e)
    best, best_c = math.inf, None
    for c in cands:
        n = float(np.linalg.norm(c))
        if not (n > 0 and math.isfinite(n)):
            continue
        c = np.ascontiguousarray(c / n)
        v = float(np.max(_core.exact_errors(R, c, r1, r2)))
        if v < best:
            best, best_c = v, c
    return best, best_c


def rotation_region_verdict(rotation: np.ndarray, rays1: np.ndarray, rays2: np.ndarray, tau: float,
                            model_error: float, centres: Sequence[np.ndarray] = ()) -> Tuple[Optional[bool], float]:
    """(inside the region {R : best error with R ≤ τ}: True / False / None undecided, best known error with R).

    Inside: the model's own error, or an exactly scored pose with rotation R (:func:`best_error_with_rotation`:
    the fixed-rotation witness and the candidate centres, e.g. the certified one), reaches τ.
    Outside: the engine's cube test at half-side 0 (Lemma 5 of docs/method.md) proves that no translation reaches
    τ with this rotation."""
    from scipy.spatial.transform import Rotation

    import certinit._core as _core
    R = np.ascontiguousarray(rotation, dtype=np.float64)
    r1 = np.ascontiguousarray(rays1, np.float64)
    r2 = np.ascontiguousarray(rays2, np.float64)
    best = min(float(model_error), best_error_with_rotation(R, r1, r2, centres)[0])
    if best <= tau:
        return True, best
    rv = Rotation.from_matrix(R).as_rotvec()
    if not _core.cube_feasible(np.ascontiguousarray(rv), 0.0, float(tau), r1, r2, False):
        return False, best
    return None, best


def camera_rotation_region_verdict(rotation: np.ndarray, points3D: np.ndarray, rays: np.ndarray, tau: float,
                                   model_error: float) -> Tuple[Optional[bool], float]:
    """Images: (is the model's rotation in {R : best error over camera centres with R ≤ τ}, best known error).

    Inside: the model's own error, or the engine's fixed-rotation optimum (an exactly scored centre), reaches τ.
    Outside: the camera-pose cube test at half-side 0 (docs/method.md §9, verified Farkas certificate) proves that
    no centre reaches τ with this rotation. Otherwise None (undecided)."""
    from scipy.spatial.transform import Rotation

    import certinit._core as _core
    R = np.ascontiguousarray(rotation, dtype=np.float64)
    X = np.ascontiguousarray(points3D, np.float64)
    v = np.ascontiguousarray(rays, np.float64)
    best = float(model_error)
    try:
        best = min(best, float(_core.camera_fixed_rotation_optimum(R, X, v)[0]))
    except Exception as e:  # the witness is only one candidate
        logger.debug("camera fixed-rotation optimum failed: %s", e)
    if best <= tau:
        return True, best
    rv = np.ascontiguousarray(Rotation.from_matrix(R).as_rotvec())
    if _core.camera_cube_test(rv, 0.0, float(tau), X, v, "first") == "pruned":
        return False, best
    return None, best


def rotation_in_survivor_cube(rotation: np.ndarray, centres: np.ndarray, half_sides: np.ndarray) -> Optional[bool]:
    """Whether the angle-axis vector of ``rotation`` lies in one of the cubes (None: no cubes). Angle-axis
    vectors of angle π have two representatives; both are tried."""
    centres = np.asarray(centres, float).reshape(-1, 3)
    h = np.asarray(half_sides, float).reshape(-1)
    if centres.shape[0] == 0:
        return None
    from scipy.spatial.transform import Rotation
    rv = Rotation.from_matrix(np.asarray(rotation, float)).as_rotvec()
    cands = [rv]
    ang = float(np.linalg.norm(rv))
    if ang > math.pi - 1e-6:
        cands.append(-rv)
    for r in cands:
        if np.any(np.all(np.abs(centres - r[None, :]) <= h[:, None] * (1 + 1e-12) + 1e-15, axis=1)):
            return True
    return False
