"""Geometry of a two-view pose for the reconstruction hook: triangulation angles, the rotation region a
certificate did not exclude, and the comparison of two relative poses (frames and units: :mod:`certinit.reconstruct`).
"""

from __future__ import annotations

import math
from typing import Tuple

import numpy as np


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
