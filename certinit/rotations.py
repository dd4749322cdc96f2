"""The one quaternion convention of certinit: unit quaternions ``(w, x, y, z)`` with ``w ≥ 0`` (COLMAP's ``qvec``
order, the ``qw, qx, qy, qz`` columns of the certificate and audit tables, ``rotation_wxyz`` of explain); and the
angle-axis maps (``rotation_exp``, ``rotation_log``, radians)."""

from __future__ import annotations

from typing import Sequence

import numpy as np


def quat_wxyz_from_matrix(R: np.ndarray) -> np.ndarray:
    """The unit quaternion ``(w, x, y, z)``, ``w ≥ 0``, of a rotation matrix (``x' = R x``)."""
    from scipy.spatial.transform import Rotation
    x, y, z, w = Rotation.from_matrix(np.asarray(R, float)).as_quat()
    q = np.array([w, x, y, z])
    return -q if q[0] < 0 else q


def matrix_from_quat_wxyz(q: Sequence[float]) -> np.ndarray:
    """The rotation matrix of a quaternion ``(w, x, y, z)`` (normalised first; either sign)."""
    from scipy.spatial.transform import Rotation
    w, x, y, z = (float(v) for v in q)
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def rotation_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of the angle-axis vector ``w`` (radians)."""
    from scipy.spatial.transform import Rotation
    return np.asarray(Rotation.from_rotvec(np.asarray(w, float)).as_matrix())


def rotation_log(R: np.ndarray) -> np.ndarray:
    """Angle-axis vector (radians, angle in [0, π]) of the rotation matrix ``R``."""
    from scipy.spatial.transform import Rotation
    return np.asarray(Rotation.from_matrix(np.asarray(R, float)).as_rotvec())
