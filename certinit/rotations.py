"""The one quaternion convention of certinit: unit quaternions ``(w, x, y, z)`` with ``w ≥ 0`` (COLMAP's ``qvec``
order, the ``qw, qx, qy, qz`` columns of the certificate and audit tables, ``rotation_wxyz`` of explain); and the
angle-axis maps (``rotation_exp``, ``rotation_log``, radians)."""

from __future__ import annotations

from typing import Sequence

import numpy as np


# The conversions on the certify path go through pycolmap (loaded there anyway): importing
# scipy.spatial.transform costs ~0.6 s, a quarter of a small project's wall time (measured on kermit).


def quat_wxyz_from_matrix(R: np.ndarray) -> np.ndarray:
    """The unit quaternion ``(w, x, y, z)``, ``w ≥ 0``, of a rotation matrix (``x' = R x``)."""
    import pycolmap
    x, y, z, w = pycolmap.Rotation3d(np.asarray(R, float)).quat
    q = np.array([w, x, y, z], float)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def matrix_from_quat_wxyz(q: Sequence[float]) -> np.ndarray:
    """The rotation matrix of a quaternion ``(w, x, y, z)`` (normalised first; either sign)."""
    import pycolmap
    w, x, y, z = (float(v) for v in q)
    xyzw = np.array([x, y, z, w], float)
    return np.asarray(pycolmap.Rotation3d(xyzw / np.linalg.norm(xyzw)).matrix())


def rotation_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of the angle-axis vector ``w`` (radians)."""
    import pycolmap
    return np.asarray(pycolmap.Rotation3d(np.asarray(w, float).reshape(3)).matrix())


def rotation_log(R: np.ndarray) -> np.ndarray:
    """Angle-axis vector (radians, angle in [0, π]) of the rotation matrix ``R``."""
    from scipy.spatial.transform import Rotation
    return np.asarray(Rotation.from_matrix(np.asarray(R, float)).as_rotvec())
