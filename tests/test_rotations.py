"""certinit.rotations: the one quaternion convention (w, x, y, z), w ≥ 0, of every stored rotation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from certinit.rotations import matrix_from_quat_wxyz, quat_wxyz_from_matrix


def test_round_trip_and_sign():
    Rs = Rotation.random(200, random_state=0).as_matrix()
    for R in Rs:
        q = quat_wxyz_from_matrix(R)
        assert q.shape == (4,) and q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
        assert np.allclose(matrix_from_quat_wxyz(q), R, atol=1e-12)
        assert np.allclose(matrix_from_quat_wxyz(-q), R, atol=1e-12)  # either sign is the same rotation


def test_known_values():
    assert np.allclose(quat_wxyz_from_matrix(np.eye(3)), [1, 0, 0, 0])
    Rz = Rotation.from_rotvec([0, 0, np.pi / 2]).as_matrix()  # 90° about z: (cos 45°, 0, 0, sin 45°)
    assert np.allclose(quat_wxyz_from_matrix(Rz), [np.sqrt(0.5), 0, 0, np.sqrt(0.5)])
    assert np.allclose(matrix_from_quat_wxyz([0, 1, 0, 0]), np.diag([1.0, -1.0, -1.0]))  # 180° about x


def test_agrees_with_pycolmap():
    pycolmap = pytest.importorskip("pycolmap")
    for R in Rotation.random(20, random_state=1).as_matrix():
        x, y, z, w = np.asarray(pycolmap.Rotation3d(R).quat, float)  # pycolmap: (x, y, z, w)
        q = np.array([w, x, y, z])
        assert np.allclose(quat_wxyz_from_matrix(R), q if w >= 0 else -q, atol=1e-12)
        assert np.allclose(np.asarray(pycolmap.Rotation3d(R).matrix()), matrix_from_quat_wxyz(q), atol=1e-12)
